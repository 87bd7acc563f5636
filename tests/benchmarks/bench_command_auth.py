"""Cost of command authentication per command: the controller's tag and the plant's check (the README
quotes it; a few microseconds, the test suite's old bound was 50 us for both on a loaded 2-core machine).
usage: python tests/benchmarks/bench_command_auth.py [--n N]
"""
import argparse
import os
import time

import numpy as np

from mpmpc_common.command_auth import KEY_BYTES, CommandKey, CommandSigner


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--n', type=int, default=20000, help='commands signed and verified (default 20000)')
    args = parser.parse_args()
    key, effort = CommandKey(os.urandom(KEY_BYTES)), np.zeros(6).tobytes()
    signer = CommandSigner(key)
    start = time.perf_counter()
    tags = [signer(i, effort) for i in range(args.n)]
    sign_us = (time.perf_counter() - start) / args.n * 1e6
    start = time.perf_counter()
    for i, tag in enumerate(tags):
        key.verify(tag, i, effort)
    verify_us = (time.perf_counter() - start) / args.n * 1e6
    print(f'command auth: sign {sign_us:.2f} us, verify {verify_us:.2f} us per command ({args.n} commands)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
