# The controller with eq. 10 alone for both directions (no command scaling by direction), on the default
# hydraulic plant: what the cylinder's asymmetry costs (docs/plant.md).
# mpmpc-sim --params config/examples/one_model_both_directions.yaml
/**:
  ros__parameters:
    controller:
      model:
        extension_gain_ratio: 1.0
