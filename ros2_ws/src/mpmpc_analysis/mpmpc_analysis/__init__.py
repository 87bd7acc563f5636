"""Offline simulator (mpmpc-sim), metrics, sweeps, HDU identification: ROS-free."""
