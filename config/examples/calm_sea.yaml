# A calmer, shorter sea from nearly ahead: mpmpc-sim --params config/examples/calm_sea.yaml
/**:
  ros__parameters:
    sea: {hs_m: 1.5, mean_period_s: 4.5, heading_deg: 170.0}
