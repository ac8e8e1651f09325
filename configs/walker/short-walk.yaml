# A short session for the bench and the demo: stand up, raise the left
# quadriceps twice, ten alternating steps, sit down. Times from arming.
schema_version: 1
kind: walker_script
name: short-walk
settle_s: 4.0
events:
  - {t_s: 0.5, handle: right, control: run}
  - {t_s: 3.0, handle: left, control: lateral}
  - {t_s: 3.4, handle: left, control: forward}
  - {t_s: 3.8, handle: left, control: forward}
  - {t_s: 4.5, handle: left, control: swing}
  - {t_s: 6.0, handle: right, control: swing}
  - {t_s: 7.5, handle: left, control: swing}
  - {t_s: 9.0, handle: right, control: swing}
  - {t_s: 10.5, handle: left, control: swing}
  - {t_s: 12.0, handle: right, control: swing}
  - {t_s: 13.5, handle: left, control: swing}
  - {t_s: 15.0, handle: right, control: swing}
  - {t_s: 16.5, handle: left, control: swing}
  - {t_s: 18.0, handle: right, control: swing}
  - {t_s: 19.5, handle: right, control: run}
