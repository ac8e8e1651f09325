# The six-channel stimulator of the seed, section 2.1 (Isakov 1993, Minzly 1993).
schema_version: 1
kind: hardware_profile
name: mizrahi-6ch
channel_count: 6
waveform: monophasic_rectangular
ranges:
  current: {min_ma: 0, max_ma: 400}
  frequency: {min_hz: 10, max_hz: 50}
  pulse_width: {min_us: 100, max_us: 300}
link:
  serial_baudrate: 1000000     # USB serial at 1 Mbaud: room for one or two EMG monitoring channels
  can_bitrate: 500000
  heartbeat_period_ms: 50     # host -> device HostHeartbeat
  status_period_ms: 50        # device -> host DeviceStatus (the device heartbeat)
  heartbeat_timeout_ms: 250   # both ends; RehaStim2 uses 1200 ms, we act 5x sooner
  ack_timeout_ms: 100
  max_retries: 2
safe_behaviour:
  grace_ms: 2000              # double stance held after link loss while standing
  ramp_down_ms: 3000          # then quadriceps ramped to 0 (a controlled sit-down)
electrical_safety:
  max_rms_current_ma: 50
  rms_density_warn_ma_per_cm2: 2.0
