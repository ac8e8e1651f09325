# A bad day on the link (docs/reliability.md): 2 % of frames dropped, 0.5 %
# with a flipped bit, 1 % duplicated, 2 % delayed by up to 30 ms, 1 %
# reordered, in both directions; and the cable pulled for 0.6 s at 8 s.
schema_version: 1
kind: link_faults
seed: 1
drop: 0.02
bitflip: 0.005
duplicate: 0.01
delay: 0.02
delay_max_ms: 30
reorder: 0.01
truncate: 0.0
cuts:
  - {at_s: 8.0, duration_s: 0.6}
