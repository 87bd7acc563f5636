"""Default parameters and the offline MPC-vs-MPMPC simulator."""
