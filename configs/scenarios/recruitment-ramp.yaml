# Seed 2.2.1 / Fig 2.8-2.10: isometric quadriceps, current ramped 30 -> 220 mA
# in 6 s and back in 6 s, force sampled at 20 Hz, at four knee angles.
schema_version: 1
kind: scenario
plant: giat-mizrahi
duration_s: 12
sample_rate_hz: 20
muscles:
  - {name: quad_0deg, params: {musculotendon: {knee_angle_deg: 0}}}
  - {name: quad_30deg, params: {musculotendon: {knee_angle_deg: 30}}}
  - {name: quad_60deg, params: {musculotendon: {knee_angle_deg: 60}}}
  - {name: quad_90deg, params: {musculotendon: {knee_angle_deg: 90}}}
stimulation:
  - {muscle: quad_0deg, ramp: {start_s: 0, up_s: 6, down_s: 6, from_ma: 30, to_ma: 220, frequency_hz: 20}}
  - {muscle: quad_30deg, ramp: {start_s: 0, up_s: 6, down_s: 6, from_ma: 30, to_ma: 220, frequency_hz: 20}}
  - {muscle: quad_60deg, ramp: {start_s: 0, up_s: 6, down_s: 6, from_ma: 30, to_ma: 220, frequency_hz: 20}}
  - {muscle: quad_90deg, ramp: {start_s: 0, up_s: 6, down_s: 6, from_ma: 30, to_ma: 220, frequency_hz: 20}}
