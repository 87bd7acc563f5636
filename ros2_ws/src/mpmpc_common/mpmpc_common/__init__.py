"""Platform geometry, Stewart kinematics, parameter loading and validation."""
