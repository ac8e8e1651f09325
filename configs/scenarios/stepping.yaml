# Intermittent stimulation as in stepping (seed 3.6): each quadriceps is off
# for the swing of its own leg; fatigue and recovery alternate.
schema_version: 1
kind: scenario
plant: giat-mizrahi
duration_s: 120
sample_rate_hz: 20
muscles:
  - {name: continuous}
  - {name: stepping}
stimulation:
  - {muscle: continuous, train: {start_s: 0, duration_s: 120, frequency_hz: 25, current_ma: 180}}
  - {muscle: stepping, train: {start_s: 0, duration_s: 120, frequency_hz: 25, current_ma: 180, on_s: 3.0, off_s: 0.8}}
