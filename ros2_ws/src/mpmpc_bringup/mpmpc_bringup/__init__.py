"""The launcher (mpmpc-launch) and its monitor, the visualizer, every console script."""
