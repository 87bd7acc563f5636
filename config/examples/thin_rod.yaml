# An almost symmetric cylinder (2 mm rod) with one model for both directions: the heave error of the
# asymmetry goes with the rod (docs/plant.md).
# mpmpc-sim --params config/examples/thin_rod.yaml
/**:
  ros__parameters:
    plant:
      hydraulic:
        rod_diameter_m: 0.002
    controller:
      model:
        extension_gain_ratio: 1.0
