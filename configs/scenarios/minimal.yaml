# The smallest scenario: explicit pulses (no current: full activation) then a train.
schema_version: 1
kind: scenario
plant: giat-mizrahi
duration_s: 3
sample_rate_hz: 100
muscles:
  - name: quad_l
    params: {}
    fatigue: true
stimulation:
  - muscle: quad_l
    pulses_s: [0.0, 0.1, 0.2]
  - muscle: quad_l
    train: {start_s: 1, duration_s: 2, frequency_hz: 30, current_ma: 200, pulse_width_us: 300, on_s: 1.0, off_s: 0.5}
