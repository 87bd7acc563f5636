# mpmpc default parameters: the paper's numbers, with where each comes from.
# Standard ROS 2 parameter YAML: it feeds every node (--ros-args --params-file)
# and the offline simulator (mpmpc-sim --params). A file passed with --params
# may override only some of these keys; unknown keys are refused.
# Units are SI (m, rad, s) except where the name says deg or mm.
/**:
  ros__parameters:
    timing:
      sample_time_s: 0.01          # paper II.B: 10 ms sampling of the time series and the loop
      lockstep_lead_samples: 2     # measured: five-process lockstep 5.0 -> 7.8x real time against one sample per /clock, 4 no faster (docs/performance.md); results do not depend on it
    sea:
      seed: 0                      # seeds the harmonic phases and the IMU noise: same seed, same run
      hs_m: 2.1                    # paper II.A: class-four sea, significant wave height
      mean_period_s: 5.4           # paper II.A: "T_z = 5.4 s"; the 173/691 constants of eq. 1 are the mean-period (T1) form
      heading_deg: 165.0           # paper II.A: angle between ship heading and wave direction (180 = head sea)
      n_harmonics: 256             # harmonics summed in the realisation (random phases, jittered frequencies)
      omega_min_rad_s: 0.25        # band of the realisation: 99.5 % of the spectrum area at T1 = 5.4 s, and all the roll/pitch response
      omega_max_rad_s: 3.5
    ship:
      speed_mps: 0.0               # forward speed for the encounter frequency; the paper's test rig has none
      rotation_centre_depth_m: 0.4 # ship rotates about a point this far below the platform base centre
      roll:                        # parametric RAO (AQWA RAOs of FIGURE 1 are not given); about 1.5 deg rms at the defaults
        natural_period_s: 7.5
        damping_ratio: 0.12
        gain: 1.013                # roll per unit wave slope; gives 1.5 deg rms over the band at the defaults
      pitch:                       # about 1.0 deg rms at the defaults
        natural_period_s: 5.5
        damping_ratio: 0.35
        gain: 0.2193               # pitch per unit wave slope; gives 1.0 deg rms over the band at the defaults
      rao_file: ''                 # CSV RAO table (frequency, heading, roll/pitch amplitude and phase; docs/sweep.md) replacing roll/pitch above; empty: parametric
    imu:
      noise_deg: 0.01              # paper II.B: uniform +-0.01 deg added to roll and pitch
      resolution_deg: 0.0          # output rounded to multiples of this (paper II.B's SINVT: 0.01 deg resolution); 0: off
      bias_deg: [0.0, 0.0]         # constant roll, pitch offset (the SINVT's 0.1 deg accuracy bounds it); a bias is not observable from roll/pitch alone
      drop_probability: 0.0        # chance that a sample is missing (published with a NaN orientation), seeded by sea.seed
      markov_sigma_deg: 0.0        # first-order Gauss-Markov (coloured) noise on top of the white noise: the bias instability of MEMS AHRS datasheets (~0.01-0.1 deg); issue 26's rig: 0.01; 0: off
      markov_time_constant_s: 0.5  # its correlation time tau (AHRS filter / bias-instability time scale, 0.1 s to minutes); issue 26's rig: 0.5 s; used only when markov_sigma_deg > 0
      latency_samples: 0           # output latency: the sample published at k measures the attitude of k - N (AHRS datasheets: a few ms of filter and transport delay); issue 26's rig: 1; 0: off
    predictor:
      method: wiener               # ar: the paper's moving average + AR (BIC, RLS); kalman: kinematic Kalman filter + AR; wiener: direct FIR Wiener predictor; wiener beats ar on every sea measured (docs/predictor.md)
      filter_window: 9             # moving-average length (odd: its (W-1)/2 lag is whole samples); chosen by measurement, see docs/modelling.md
      data_window: 80              # N, counted in lag_spacing steps: 80 x 20 samples = 16 s (paper II.B: N = 50 at m = 1); chosen by measurement, see docs/modelling.md
      max_order: 12                # BIC searches orders 1..max_order; chosen by measurement, see docs/modelling.md
      lag_spacing: auto            # AR lags m, 2m, .., pm samples apart (1: eq. 2 literally); auto = (W-1)/2 + N_d + N_p = 20: no step feeds on a prediction; by measurement, see docs/modelling.md
      reselect_period_steps: 250   # BIC re-selects the order every this many samples (2.5 s); accuracy is the same from 30 to 300, see docs/modelling.md
      covariance_limit: 1.0e+12    # RLS covariance trace bound; above it the window is refitted in batch
      kalman:                      # method kalman: the de-noiser in front of the AR models
        states: 4                  # angle, rate, acceleration, jerk (constant-jerk model); by measurement, docs/predictor.md
        process_density: 0.01      # white noise on the jerk's derivative [rad^2/s^7]; by measurement, docs/predictor.md
      wiener:                      # method wiener: direct least squares of every horizon step on block means of the measurements
        blocks: 16                 # regressors per channel: 16 blocks reach 1.6 s back; by measurement, docs/predictor.md
        block_samples: 10          # each block averages 10 samples (100 ms)
        window_samples: 3000       # least-squares window: the last 30 s
        ridge: 1.0e-7              # diagonal loading of the Gram matrix [rad^2]: carries the first rows (the RLS start P = I / ridge), ~the noise level of its weakest directions in a full window; by measurement, docs/predictor.md
        cross_channel: true        # roll and pitch answer the same waves: both channels' blocks predict each
        cross_channel_rows: 1000   # ... once the window holds 10 s of rows (twice the regressors need more); before, each channel predicts itself; by measurement, docs/predictor.md
        recent_blocks: 0           # short blocks of 1, 2, 4, .. samples before the blocks (the newest samples): for an IMU with coloured (Gauss-Markov) error, docs/predictor.md "Rig-grade IMU"; 0 = the 16 x 10 layout alone
        long_blocks: 0             # blocks of long_block_samples after the blocks (an older past); 0 = none
        long_block_samples: 40     # samples per long block (0.4 s); used only with long_blocks > 0
      stale_timeout_s: 0.05        # no IMU sample for this long: the forecast is marked stale
      imu_latency_samples: 0       # the IMU's output latency as its datasheet gives it (a fact the user knows, not the sea): the forecast reaches this much further so it still covers k+1 .. k+H of the true attitude; 0: none
    controller:
      mode: mpmpc                  # mpc (reference = current measurement) or mpmpc (reference = AR forecast)
      prediction_horizon: 10       # paper TABLE 4: N_p = 10
      control_horizon: 3           # N_c: TABLE 4 is garbled; chosen by measurement (see docs/modelling.md)
      du_weight: 0.5               # paper TABLE 4: weight on the input increments, with y in mm (eq. 10's unit)
      observer_poles: [0.6, 0.62, 0.64, 0.66]  # discrete poles of the eq. 17 observer (pole placement)
      valve_limit: 10.0            # |u| bound of the valve command (eq. 10 input units)
      constraints: qp              # none: raw unconstrained move; clip: command clipped to valve_limit (paper: no constraints stated); qp: eq. 15 under valve (hard), stroke and leg-speed (soft) limits, equal to the unconstrained move when nothing binds
      leg_speed_limit_mps: 0.5     # qp: rated piston speed of standard industrial cylinders with end cushioning (ISO 6020/2 mill-type data sheets: 0.5 m/s); the default sea needs ~0.1 m/s, eq. 10 at the valve limit gives 0.8 m/s
      forecast_wait_s: 0.005       # real time: a sample whose forecast is later than this runs without it, so its command still meets the deadline
      forecast_reuse_samples: 5    # real time: ...then on the newest forecast up to 5 samples (50 ms) older, moved on to its stamp, else as traditional MPC: over the tracked samples a forecast 5 samples old, moved on, is at most 0.046-0.056 deg off the ship (a fresh one 0.030-0.038), traditional MPC's held reference 0.70-0.92 deg (tests/benchmarks/bench_forecast_reuse.py)
      model:                       # what the controller believes of the HDU (mpmpc-identify prints a drop-in replacement)
        numerator: [79.216]                      # paper eq. 10: valve input -> displacement in mm
        denominator: [1.21e-4, 9.1e-3, 0.98, 0.01]
        delay_steps: 6                           # paper FIGURE 11: 6 samples = 60 ms; also N_d of MPMPC
        extension_gain_ratio: 1.15               # extension / retraction velocity gain: sqrt(A1/A2) = sqrt(1/0.75) of the 40/20 mm cylinder's nameplate, the textbook ratio of a valve-controlled differential cylinder (paper III.B: the two directions differ); mpmpc-identify measures it (1.0 = eq. 10 alone for both)
      legs:                        # per-leg corrections of the common model (mpmpc-identify --legs all writes them); neutral values = the common model for every leg
        extension_gain_scale: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]   # each leg's extending gain / the model's (after extension_gain_ratio); 1 = identical legs, as the paper's rig is modelled
        retraction_gain_scale: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]  # each leg's retracting gain / the model's
        extra_delay_steps: [0, 0, 0, 0, 0, 0]                  # each leg's dead time beyond delay_steps (a slower amplifier or longer hose); 0 = paper FIGURE 11's 60 ms for all
        overlap: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]                # valve overlap per leg, fraction of the full opening (servo valves: ~0, proportional valves with overlapped spools: 1-5 %); 0 = zero-lap, as eq. 10 assumes
      adaptation:                  # online RLS of each leg's extension and retraction gain (docs/modelling.md); off: the gains are the fixed ones above
        enabled: false
        forgetting: 0.998                        # memory of 1 / (1 - 0.998) = 500 samples = 5 s, about one wave period: follows a payload change within a few periods, averages the leg sensor's quantisation over hundreds of samples
        gain_bounds: [0.5, 2.0]                  # estimates kept within half and twice the identified gains (a payload or supply change moves the gain tens of %, not 2x)
    plant:
      model: hydraulic             # hydraulic: valve-controlled asymmetric cylinders under the rigid platform; linear: eq. 10 itself (reference)
      linear:                      # the linear reference plant: the controller's own model
        numerator: [79.216]                      # paper eq. 10
        denominator: [1.21e-4, 9.1e-3, 0.98, 0.01]
        delay_steps: 6                           # paper FIGURE 11: 60 ms
      hydraulic:                   # the hydraulic plant (mpmpc_plant.hydraulics): one 40/20 mm cylinder, 200 mm stroke, and its valve per leg; absolute pressures
        dead_time_s: 0.06                        # paper FIGURE 11: 60 ms from command to motion (signal path, amplifier); a whole number of samples
        tolerance: 1.0e-6                        # adaptive Dormand-Prince 5(4) steps: RMS local error a step <= 1e-6 of 1 mm, 1 MPa, ... (hydraulic_plant.error_scales); by measurement (tests/benchmarks/bench_plant_integrator.py, docs/plant.md): on the default run legs within 0.01 um and pressures 70 Pa of tolerance 1e-11, 5.9 steps a sample
        supply_pressure_pa: 10.0e+6              # 100 bar constant-pressure supply, usual for a small servo-proportional unit
        tank_pressure_pa: 0.2e+6                 # 1 bar gauge back-pressure of the return line (2 bar absolute)
        vapour_pressure_pa: 5.0e+3               # cavitation (air release) pressure of mineral oil, 0.05 bar absolute
        relief_pressure_pa: 14.0e+6              # chamber relief valves crack at 140 bar, 40 % above supply
        relief_conductance_m3_s_pa: 5.0e-10      # 1 L/s (the valve's full flow and more) at 20 bar above cracking: a direct relief's override
        bulk_modulus_pa: 1.2e+9                  # effective: mineral oil 1.6 GPa softened by hoses and entrained air (1.0-1.4 GPa usual)
        bore_diameter_m: 0.040                   # 40 mm bore: a standard size; 12.6 kN at supply, far above the ~240 N static leg load, so the speed is set by the valve, not the load
        rod_diameter_m: 0.020                    # 20 mm rod: area ratio n = A2/A1 = 0.75; extension then ~1.15x faster than retraction at one opening
        dead_volume_a_m3: 1.0e-4                 # 100 cm3: valve passages, manifold and ~1 m of 10 mm hose per side; keeps the oil column above 800 rad/s at mid-stroke
        dead_volume_b_m3: 1.0e-4
        valve_rated_flow_m3_s: 7.75e-4          # per metering edge fully open at 35 bar (46.5 L/min, an NG6 servo-proportional valve): sized so the mean of the extension and retraction small-signal speeds under the static load is eq. 10's 79.216 / 0.98 = 80.8 mm/s per input unit
        valve_rated_drop_pa: 3.5e+6              # rating drop per edge (70 bar across the valve), the servo-valve convention
        valve_laminar_pressure_pa: 3.0e+5        # the orifice law turns laminar below 3 bar drop (SimHydraulics-style regularisation); the working drops are 30-70 bar
        spool_natural_freq_rad_s: 90.0           # eq. 10's complex pole pair: s^2 + 75.2 s + 8099 (14.3 Hz, a proportional valve's bandwidth); the oil column (~850 rad/s) is far above it
        spool_damping_ratio: 0.418                # eq. 10: the pair s^2 + 75.2 s + 8098 has w = 89.99 rad/s, zeta = 0.4178
        internal_leakage_m3_s_pa: 2.0e-13        # across the piston: 0.12 L/min at 100 bar (low-friction servo seals)
        external_leakage_m3_s_pa: 1.0e-14        # rod seal to the drain: practically tight
        viscous_friction_n_s_m: 800.0            # seals and joints, B_p of eq. 8: 65 N at 80 mm/s
        coulomb_friction_n: 60.0                 # breakaway of low-friction servo seals on a 40 mm bore
        friction_smoothing_mps: 0.002            # Coulomb friction reaches 76 % at 2 mm/s (tanh); numerics, not physics
        end_stop_stiffness_n_m: 1.0e+8           # stroke-end stops: 0.13 mm deflection at the full 12.6 kN cylinder force
        end_stop_damping_n_s_m: 2.0e+4           # about 0.3 of critical damping with the platform's mass per leg
      platform:                    # moving body of the hydraulic plant (mpmpc_plant.platform_dynamics); the lower platform (TABLE 5: 65 kg) is fixed to the ship and does not enter
        upper_mass_kg: 75.0                      # paper TABLE 5
        upper_com_height_m: 0.025                # a 50 mm thick plate on the upper joints
        upper_inertia_kgm2: [5.69, 5.69, 11.34]  # uniform disc of 75 kg, 0.55 m radius, 50 mm thick: m (3 r^2 + t^2) / 12 and m r^2 / 2
        hdu_moving_mass_kg: 5.0                  # of TABLE 5's 25 kg HDU: rod (20 mm x 0.5 m steel, 1.2 kg), piston 0.6 kg, rod eye and upper joint 3 kg, lumped at b_i; barrel, valve and manifold (20 kg) ride on the base
        payload_mass_kg: 0.0                     # nothing on the platform, as the paper's rig
        payload_com_m: [0.0, 0.0, 0.2]           # centre of mass in {p} of a payload when one is set: on the axis, 0.2 m up
        payload_inertia_kgm2: [0.0, 0.0, 0.0]    # principal, about its own centre of mass ({p} axes): a point mass unless set
        payload_from_s: 0.0                      # on the platform from the start; > 0: set down then, moving with the plate (a load step)
      valve:                       # a real valve's imperfections, fractions of the rated spool opening (docs/plant.md); 0 = the ideal zero-lap valve eq. 10 was fitted to
        overlap: 0.0                             # per metering edge: zero-lap servo and servo-proportional valves (Moog D63x, Rexroth 4WRPEH class) 0-0.5 %; proportional valves with positive overlap (Rexroth 4WRE, Parker D*FW class) 5-20 %
        hysteresis: 0.0                          # spool position vs command loop width (ISO 10770-1 test): servo-proportional catalogues <= 0.1-0.2 %, proportional valves with spool feedback ~1 %, without 3-5 %
        null_bias: 0.0                           # spool offset at zero command (ISO 10770-1 null bias): factory-set near 0, drifts ~0.5-2 % with temperature and supply pressure
        edge_gain_mismatch: 0.0                  # flow gain of the extending over the retracting edges: servo valve catalogues quote symmetry within 10 %
      supply:                      # the six valves' supply (docs/plant.md)
        model: constant                          # constant: plant.hydraulic.supply_pressure_pa, whatever the legs draw (eq. 10's world); accumulator: a pump, relief and gas accumulator, supply pressure a state that sags
        pump_flow_m3_s: 5.0e-4                   # fixed-displacement pump: 30 L/min, a small power pack; config/examples/rig.yaml sizes it to the legs' rms demand
        relief_override_pa: 1.0e+6               # the relief cracks at supply_pressure_pa and passes the full pump flow 10 bar higher: a direct-acting relief's p-Q curve (5-15 bar override)
        accumulator_volume_m3: 1.0e-3            # 1 L gas volume at precharge: a small bladder accumulator (issue 26's rig)
        precharge_ratio: 0.7                     # gas precharge over supply pressure: below the working pressure so the bladder never seats in service (bladder accumulators: p0 <= 0.9 p_min)
        polytropic_exponent: 1.4                 # adiabatic nitrogen: compression and expansion in seconds (isothermal, n = 1, takes minutes); the accumulator sizing law p V^n = const
        line_volume_m3: 5.0e-4                   # oil between pump, accumulator and the six valves: ~2 m of 16 mm hose and a manifold, compressed at plant.hydraulic.bulk_modulus_pa
      leg_sensor:                  # the leg lengths the plant reports (lengths_m), both 0 = the true lengths
        resolution_m: 0.0                        # magnetostrictive cylinder position sensors (Temposonics, Balluff BTL class): 1-10 um resolution
        noise_m: 0.0                             # white noise sigma per reading, seeded by rig.seed: ~1 um for those sensors
      guard:                       # the plant's own envelope, whatever it is sent (a wrong controller, a foreign publisher)
        valve_limit: 10.0          # the valve's input range (eq. 7: u = K_v x_v, full spool opening at 10)
        slew_limit: 5.0            # per 10 ms sample: full range in 40 ms; nominal runs change by <= 2.9 (MPMPC warm-up, Hs 4 m), ~0.2 otherwise
        taper_m: 0.005             # last 5 mm before a stroke end: commands toward it taper to zero (nominal legs stay >= 7.8 mm away at Hs 4 m)
      command_timeout_s: 0.05      # commands silent this long: valves to zero, legs hold
      tick_lead_s: 0.002           # real time: the HDUs advance 2 ms before each sample
    rig:                           # what makes one rig's six legs differ (mpmpc_plant.rig); each factor 1 + s U(-1, 1) per leg; 0 = six identical legs
      seed: 0                                    # seeds the per-leg spread and the leg sensor noise, not the sea: a rig keeps its legs in every sea
      flow_gain_spread: 0.0                      # valve flow gain (all four edges) of each leg
      friction_spread: 0.0                       # viscous and Coulomb friction of each leg
      leakage_spread: 0.0                        # internal and external leakage of each leg
      late_legs: 0                               # this many legs (drawn from seed) have a dead time one sample longer
    platform:
      base_radius_m: 0.600         # paper TABLE 5: R_a = 600 mm
      base_short_side_m: 0.075     # paper TABLE 5: l_a = 75 mm
      top_radius_m: 0.500          # paper TABLE 5: R_b = 500 mm
      top_short_side_m: 0.055      # paper TABLE 5: l_b = 55 mm
      home_leg_length_m: 0.905     # paper TABLE 5: initial HDU length 905 mm
      leg_min_m: 0.805             # stroke range of the HDUs (+-100 mm about home)
      leg_max_m: 1.005
    sim:
      settle_s: 5.0                # errors are scored after this settling time
    operability:                   # limits of mpmpc-sweep's workability (a run is operable when all four hold; maxima over the scored part of the run); see docs/sweep.md
      leg_error_max_mm: 2.0        # no published criterion: a project choice between the paper's maximal errors at Hs 2.1 m (MPMPC 0.96 mm, MPC 4.72 mm, section IV)
      residual_roll_deg: 2.0       # peak roll of a helideck on a small vessel in the HCA Helideck Limitations List (CAP 437 guidance: +-2 deg; +-3 deg for large units), applied to the platform's top
      residual_pitch_deg: 2.0      # the same source, peak pitch
      residual_heave_mm: 2.0       # no published displacement criterion (helideck criteria bound heave rate); the leg-error limit, which a common-mode leg error turns into about as much heave
    safety:                        # input checks of every subscription (mpmpc_common.input_checks); a message that fails one is dropped and counted by reason
      stamp_future_s: 0.05         # 5 samples: all nodes read one host clock (real time), and in lockstep a message leads the receiver's /clock by at most timing.lockstep_lead_samples + 1 samples (a rule); beyond is a broken clock
      stamp_past_s: 0.5            # the subscriptions' queue depth (50 samples): a queued backlog is still used (the predictor's window stays whole), anything older is a replay or a broken clock
      quaternion_tolerance: 1.0e-3 # orientations are normalised (float32 roundoff is 1e-7); a zero, scaled or garbage quaternion is off by far more
      attitude_limit_deg: 25.0     # the stroke compensates ~8.5 deg of roll or pitch; the roughest sea run here (Hs 3 m, 135 deg) rolls 18 deg and must still flow (the legs saturate); 30 deg is no sea this platform works in
      attitude_jump_deg: 2.0       # a forecast starts one or two samples after the last IMU sample: at most 0.3 deg apart at 18 deg roll amplitude, 7.5 s period (15 deg/s)
      ship_rate_limit_deg_s: 30.0  # the plant's base follows a ship pose at most this fast: twice the fastest sea run here (18 deg at 7.5 s: 15 deg/s); whipped at 2 deg a sample the simulated legs leave the stroke with the valves shut, at 0.25 deg they stay inside
      leg_margin_m: 0.01           # the hydraulic end stops deflect 0.13 mm at full force; a leg 10 mm beyond its stroke is a broken sensor
      imu_source: simulated        # the simulated ship's /imu is signed like every chain message; driver: a real IMU driver (cannot sign), guarded by what a sensor is (mpmpc_common.input_checks.ImuSourceGuard)
      imu_period_tolerance: 0.2    # driver IMU: stamp spacing within 20 % of a whole period; an IMU's output rate comes from its own oscillator (ppm-level drift); a driver that stamps on arrival over USB/serial adds up to ~1 ms of stamp jitter, so spacings within 2 ms, a second stream 5 ms off is far outside
      command_key_file: ''         # a node run by hand: the key (mode 0600 file) its valve commands and chain messages are signed and checked with; mpmpc-launch never sets it (its run key goes to the nodes on pipes); empty and no launcher: no authentication, the plant warns
