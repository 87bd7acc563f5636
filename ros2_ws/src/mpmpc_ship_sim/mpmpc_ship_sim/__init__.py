"""Ship motion from the ITTC wave spectrum and parametric RAOs, plus IMU noise."""
