# Standing in the walker on the Giat/Mizrahi muscle (docs/controllers.md).
schema_version: 1
kind: evaluation_scenario
name: standing-giat
plant: giat
seed: 1
duration_s: 400
stimulation: {frequency_hz: 20, pulse_width_us: 300, ceiling_ma: 220}
standing:
  load_share: 0.5            # double stance: each knee carries half of what the walker does not
  margin: 0.1                # target = holding force x 1.1
  warmup_s: 3
  leg: {body_mass_kg: 70, walker_share: 0.3}
disturbances:                # walker weight shifts (the handles' load cells report them)
  - {t_s: 30, load_share: 0.6, duration_s: 4}
  - {t_s: 50, load_share: 0.4, duration_s: 4}
  - {t_s: 80, load_share: 0.6, duration_s: 4}
calibration: {fatigue_test_ma: 160, fatigue_test_s: 90}
mismatch: [-0.2, 0.0, 0.2]
sensor: force
