# A higher sea from 25 deg off the bow (8.7 deg roll): mpmpc-sim --params config/examples/quartering_sea.yaml
/**:
  ros__parameters:
    sea: {hs_m: 2.5, mean_period_s: 6.0, heading_deg: 155.0}
