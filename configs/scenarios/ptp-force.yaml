# Seed 2.4 / Fig 2.17: M-wave PTP against force during a fatiguing run at 22 Hz
# (the suppressor timing of seed 2.3 was set for 22 Hz).
schema_version: 1
kind: scenario
plant: giat-mizrahi
duration_s: 180
sample_rate_hz: 22
muscles:
  - {name: quad}
stimulation:
  - {muscle: quad, train: {start_s: 0, duration_s: 180, frequency_hz: 22, current_ma: 220, pulse_width_us: 300}}
emg:
  muscles: [quad]
  seed: 1
