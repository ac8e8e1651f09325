# The demo's session (fes demo): stand up, six alternating steps while each
# leg can still carry the patient alone, then stand on the standing
# controller (issue 26: in a walking programme it keeps the programme's
# level and raises it as the muscles tire) with one margin step up on the
# left quadriceps, sit down. Times from arming.
schema_version: 1
kind: walker_script
name: walk-then-stand
settle_s: 4.0
events:
  # A step every 1.8 s: a swing starts about 0.43 s after its press and
  # lasts 0.8 s, which leaves about 0.57 s of double stance before the next
  # press against the programme's 200 ms minimum. At 1.5 s it left 0.27 s,
  # and a loaded machine (the swing's end 80 ms late) had the sixth step
  # refused (stop 35: "double stance 189 ms since the last swing").
  - {t_s: 0.5, handle: right, control: run}
  - {t_s: 4.0, handle: left, control: swing}
  - {t_s: 5.8, handle: right, control: swing}
  - {t_s: 7.6, handle: left, control: swing}
  - {t_s: 9.4, handle: right, control: swing}
  - {t_s: 11.2, handle: left, control: swing}
  - {t_s: 13.0, handle: right, control: swing}
  - {t_s: 15.0, handle: left, control: lateral}
  - {t_s: 15.4, handle: left, control: forward}
  - {t_s: 55.0, handle: right, control: run}
