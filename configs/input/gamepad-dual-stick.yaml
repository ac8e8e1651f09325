# A USB dual-stick gamepad standing in for the two walker handles (evdev codes).
# Left stick = left handle, right stick = right handle; shoulder buttons swing;
# START = run. Axis values are normalised to -1..1 before the dead-band.
schema_version: 1
kind: gamepad_map
name: dual-stick
axes:
  - {code: ABS_X, handle: left, negative: lateral, positive: medial}
  - {code: ABS_Y, handle: left, negative: forward, positive: backward}
  - {code: ABS_RX, handle: right, negative: medial, positive: lateral}
  - {code: ABS_RY, handle: right, negative: forward, positive: backward}
buttons:
  - {code: BTN_TL, handle: left, control: swing}
  - {code: BTN_TR, handle: right, control: swing}
  - {code: BTN_START, handle: right, control: run}
deadband: 0.35
hysteresis: 0.1
