"""One BLAS thread for every step-wise loop (ROS-free, so the offline tools use it too)."""
from __future__ import annotations

from threadpoolctl import threadpool_limits


def single_threaded_blas() -> threadpool_limits:
    """Run numpy's BLAS/LAPACK on the calling thread only.

    Our matrices are small (at most the predictor's 1360 x 13 BIC regression), where
    OpenBLAS threads gain nothing; on a loaded machine waking them cost ~10 ms, a
    missed control deadline at every AR order re-selection, and made the offline
    simulator 5x slower. One thread also keeps results independent of the core count.
    Returns the limiter: used as a context manager it restores the previous limits on exit.
    """
    return threadpool_limits(limits=1, user_api='blas')
