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
  - {t_s: 0.5, handle: right, control: run}
  - {t_s: 4.0, handle: left, control: swing}
  - {t_s: 5.5, handle: right, control: swing}
  - {t_s: 7.0, handle: left, control: swing}
  - {t_s: 8.5, handle: right, control: swing}
  - {t_s: 10.0, handle: left, control: swing}
  - {t_s: 11.5, handle: right, control: swing}
  - {t_s: 14.0, handle: left, control: lateral}
  - {t_s: 14.4, handle: left, control: forward}
  - {t_s: 55.0, handle: right, control: run}
