"""Delay-aware augmented incremental MPC per leg; traditional MPC and MPMPC reference handling."""
