# Seed 2.2.2 / Fig 2.11: three minutes of continuous supramaximal stimulation.
schema_version: 1
kind: scenario
plant: giat-mizrahi
duration_s: 180
sample_rate_hz: 10
muscles:
  - {name: quad}
stimulation:
  - {muscle: quad, train: {start_s: 0, duration_s: 180, frequency_hz: 30, current_ma: 300, pulse_width_us: 300}}
