"""Hydraulic drive unit model (identified transfer function plus transport delay)."""
