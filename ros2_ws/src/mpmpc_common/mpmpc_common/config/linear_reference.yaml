# The linear reference: the plant is the controller's own model (paper eq. 10 behind its 60 ms delay),
# and the controller, knowing that plant extends and retracts alike, does not scale its commands by
# direction. What is left is what the predictor and the MPC themselves leave: the upper bound of what
# the method can do. Use it as --params (mpmpc-sim, mpmpc-launch, mpmpc-identify).
/**:
  ros__parameters:
    plant:
      model: linear
    controller:
      model:
        extension_gain_ratio: 1.0
