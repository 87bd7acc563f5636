# The rough sea with limits tight enough that the valve and the leg speed bind too, to show what the
# constrained MPC (controller.constraints: qp) does against clipping (clip):
# mpmpc-sim --params config/examples/rough_sea_tight_limits.yaml   (and with constraints: clip)
/**:
  ros__parameters:
    sea:
      hs_m: 4.0
      mean_period_s: 7.0
    controller:
      valve_limit: 2.0
      leg_speed_limit_mps: 0.08
