# A sea where the stroke binds: Hs 4 m, mean period 7 s (the default heading 165 deg).
# mpmpc-sim --params config/examples/rough_sea.yaml
/**:
  ros__parameters:
    sea:
      hs_m: 4.0
      mean_period_s: 7.0
