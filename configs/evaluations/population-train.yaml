# The training population of issue 15: the same conditions as
# population-giat.yaml on other patients (seed 1000); bench/train_gains.py
# chooses the controller gains here, never on the evaluation population.
schema_version: 2
kind: evaluation_scenario
name: population-train
plant: giat
population: {size: 20, seed: 1000}
purpose: training           # the gains are chosen on these patients (bench/train_gains.py)
drift_pct: 10                # every drifting trait 10 % off between calibration and use
duration_s: 400
stimulation: {frequency_hz: 20, pulse_width_us: 300, ceiling_ma: 220}
standing:
  margin: 0.3                # target = holding force (measured, calibration below) x 1.3: covers the largest unannounced shift below
  warmup_s: 3
  leg: {body_mass_kg: 70, walker_share: 0.4}
random_disturbances:         # drawn per patient, the same for every strategy; nobody tells the controller
  every_s: 20
  duration_s: [2, 5]
  left_share_dev: 0.1        # weight shifts up to 0.6 / 0.4 between the legs
  walker_share_dev: 0.05     # the arms take 0.35-0.45 of the body weight
calibration:                 # on the calibration day: the ramp, the fatigue test, and
  fatigue_test_ma: 160       # the holding test (standing, the current lowered until a
  fatigue_test_s: 90         # knee gives: the load measured, not assumed)
  holding_test: true
mismatch:                    # the controller's values off the calibrated / true ones, signs random per patient
  signs: random
  pct: {threshold_ma: 10, slope_per_ma: 10, midpoint_ma: 10, max_force_n: 10, tau_fatigue_s: 20,
        floor: 20, tau_recovery_s: 30, walker_share: 10, posture_offset_deg: 10, quad_moment_arm_m: 5}
sensor:
  - {kind: force, noise_sd_pct: 10, delay_ms: 20}        # SD 10 % of the nominal target
  - {kind: knee_angle, noise_sd_pct: 10, delay_ms: 20}   # SD 10 % of the 30 deg buckle angle: 3 deg
controller: {sensor_delay_ms: 20}                        # the latency the controller is told
