# The realistic rig (issue 26), fixed there so that it cannot drift toward the controller: a world
# the controller was not built for. Only the plant, the sensors and the sea; what commissioning gives
# the controller (mpmpc-identify --legs all, the IMU's datasheet latency) is a file of its own.
#   mpmpc-sim --params config/examples/rig.yaml
#   python tests/benchmarks/bench_rig.py          # the scenario table: each effect alone, then this
/**:
  ros__parameters:
    sea:
      omega_max_rad_s: 10.0        # the ITTC spectrum continued to 10 rad/s: its tail (omega^-5) carries 0.2 % of the pitch rms but the fastest motion a forecast must follow
      n_harmonics: 768             # the default's frequency spacing (3.25 rad/s / 256) over the wider band: no shorter repeat period
    imu:
      resolution_deg: 0.01         # paper II.B: the SINVT's 0.01 deg resolution
      bias_deg: [0.06, -0.04]      # inside the SINVT's 0.1 deg accuracy (paper II.B): a mounting / levelling offset no roll-pitch measurement sees
      markov_sigma_deg: 0.01       # coloured error of a filtered AHRS output (first-order Gauss-Markov, the usual datasheet model of bias instability), on top of the white +-0.01 deg of imu.noise_deg
      markov_time_constant_s: 0.5
      latency_samples: 1           # the AHRS's output is one 10 ms sample late (filtering and transport: a few ms, rounded up to the sample)
    plant:
      valve:
        overlap: 0.02              # 2 % of the rated opening per edge: a proportional valve with a positive-overlap spool (servo valves are zero-lap, proportional valves 5-20 % before electronic compensation; 2 % is what remains of a compensated one)
        hysteresis: 0.005          # 0.5 % of the rated opening: a proportional valve with position feedback (datasheet class < 0.5 %)
        null_bias: 0.003           # 0.3 % of the rated opening: a null offset left after adjustment
      platform:
        payload_mass_kg: 300.0     # a 300 kg payload, 4x the upper platform (paper TABLE 5: 75 kg)
        payload_com_m: [0.05, 0.0, 0.35]          # a 0.6 m cube on the 50 mm plate: its centre 0.3 m above the plate, 0.05 m off-centre
        payload_inertia_kgm2: [18.0, 18.0, 18.0]  # the uniform 0.6 m cube of 300 kg: m (a^2 + a^2) / 12
      supply:
        model: accumulator         # one power unit for all six valves: supply pressure sags when the legs draw together
        pump_flow_m3_s: 1.6e-4     # fixed-displacement pump sized to the six legs' rms flow demand on rough_sea (9.56 L/min), not their peak (25.6 L/min): python tests/benchmarks/bench_rig.py --pump-demand
        accumulator_volume_m3: 1.0e-3   # a 1 L gas (bladder) accumulator
        precharge_ratio: 0.7            # precharged to 0.7 x the supply pressure
      leg_sensor:
        resolution_m: 1.0e-5       # 0.01 mm: a magnetostrictive position sensor's resolution class
    rig:
      seed: 0                      # seeds the legs' spread (rig seeds 0-2 in the scenario table)
      flow_gain_spread: 0.1        # +-10 %: valve-to-valve flow-gain tolerance
      friction_spread: 0.1         # +-10 %: seal-to-seal friction
      leakage_spread: 0.1          # +-10 %: piston and rod seal leakage
      late_legs: 1                 # one leg's dead time is one sample longer (70 ms: a slower amplifier or a longer signal path)
