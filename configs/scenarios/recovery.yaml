# Seed 2.6 / 3.9: three minutes of fatigue, then 1, 6 or 15 minutes of rest,
# then a 5 s test train: partial recovery, more with longer rest.
schema_version: 1
kind: scenario
plant: giat-mizrahi
duration_s: 1090
sample_rate_hz: 5
muscles:
  - {name: rest_1min}
  - {name: rest_6min}
  - {name: rest_15min}
stimulation:
  - {muscle: rest_1min, train: {start_s: 0, duration_s: 180, frequency_hz: 30, current_ma: 300}}
  - {muscle: rest_1min, train: {start_s: 240, duration_s: 5, frequency_hz: 30, current_ma: 300}}
  - {muscle: rest_6min, train: {start_s: 0, duration_s: 180, frequency_hz: 30, current_ma: 300}}
  - {muscle: rest_6min, train: {start_s: 540, duration_s: 5, frequency_hz: 30, current_ma: 300}}
  - {muscle: rest_15min, train: {start_s: 0, duration_s: 180, frequency_hz: 30, current_ma: 300}}
  - {muscle: rest_15min, train: {start_s: 1080, duration_s: 5, frequency_hz: 30, current_ma: 300}}
