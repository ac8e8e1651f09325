# Ding et al. 2003: intermittent 33 Hz trains (1 s on, 1 s off) for three
# minutes, with and without fatigue, and with the Hmed 2018 intensity mapping.
schema_version: 1
kind: scenario
plant: ding2003
duration_s: 180
sample_rate_hz: 100
muscles:
  - {name: published, fatigue: false, params: {intensity_mapping: false}}
  - {name: fatiguing, params: {intensity_mapping: false}}
  - {name: at_120ma, params: {intensity_mapping: true}}
stimulation:
  - {muscle: published, train: {start_s: 0, duration_s: 180, frequency_hz: 33, on_s: 1, off_s: 1}}
  - {muscle: fatiguing, train: {start_s: 0, duration_s: 180, frequency_hz: 33, on_s: 1, off_s: 1}}
  - {muscle: at_120ma, train: {start_s: 0, duration_s: 180, frequency_hz: 33, current_ma: 120, on_s: 1, off_s: 1}}
