# The wearable training population (issue 26): the conditions of
# wearable-giat.yaml (no force transducer: the clinic's goniometer, the
# handle load cells and the gated M-wave, the same drift, weight shifts and
# mismatch) on the training population's patients (seed 1000, as
# population-train.yaml). The knee probe's settings (bench/train_gains.py
# --probe) and the forecast's prior (bench/forecast_training.py) are chosen
# here, never on the evaluation populations. A test checks that it differs
# from wearable-giat.yaml only in name, population and purpose.
schema_version: 2
kind: evaluation_scenario
name: wearable-train
plant: giat
population: {size: 30, seed: 1000}
purpose: training           # the probe and the forecast are chosen here, never on wearable-giat
drift_pct: 10
duration_s: 400
stimulation: {frequency_hz: 20, pulse_width_us: 300, ceiling_ma: 220}
standing:
  margin: 0.3
  warmup_s: 3
  leg: {body_mass_kg: 70, walker_share: 0.4}
random_disturbances:
  every_s: 20
  duration_s: [2, 5]
  left_share_dev: 0.1
  walker_share_dev: 0.05
calibration: {fatigue_test_ma: 160, fatigue_test_s: 90}
mismatch:
  signs: random
  pct: {threshold_ma: 10, slope_per_ma: 10, midpoint_ma: 10, max_force_n: 10, tau_fatigue_s: 20,
        floor: 20, tau_recovery_s: 30, walker_share: 10, posture_offset_deg: 10, quad_moment_arm_m: 5}
strategies: [open_loop_max, open_loop_80pct, feedforward, feedforward_feedback, oracle]
sensor:
  - {kind: emg, noise_sd_pct: 10, delay_ms: 20}          # PTP SD 10 % of the reading
  # A goniometer as fitted in the clinic (docs/controllers.md, "The yardstick"):
  # 0.3 deg noise, reading 1 deg straighter than the knee is, and straighter
  # by 0.15 deg more every minute (strap slip): both the unflattering way.
  - {kind: knee_angle, noise_sd_deg: 0.3, bias_deg: -1.0, drift_deg_per_min: -0.15, delay_ms: 20}
  # A load cell in each walker handle (docs/controllers.md, "Results on
  # sensors a patient can wear"): SD 2.5 % of one handle's nominal load
  # (137 N: 3.4 N), a 1 % offset, 20 ms late.
  - {kind: handle_load, noise_sd_pct: 2.5, bias_pct: 1.0, delay_ms: 20}
controller:                  # the knee gains bench/train_gains.py chose for a 1 deg goniometer
  sensor_delay_ms: 20
  knee_noise_deg: 0.3
  knee_deadband_deg: 2
  knee_kp_per_deg: 0.3
  max_rise_ma_per_s: 1000
  # The use-day knee-lock anchor (control/knee_probe.py): lower the current
  # once the knee is locked until the goniometer shows it leave its stop,
  # stand 15 % above the level that held. The rate was chosen on the
  # training patients (wearable-train.yaml, 8 patients x 120 s: 0.01, 0.03,
  # 0.06 per s; docs/controllers.md). Off: on all 30 training patients
  # x 400 s it gained 0.01 of median and cost the lighter need's worst
  # patient half his standing time (0.50 of open_loop_max, 0.99 without
  # it; p10 0.98 against 1.00): a level found just above the need meets
  # the next weight shift (docs/controllers.md, stop 33).
  knee_probe: false
  probe_rate_per_s: 0.06
