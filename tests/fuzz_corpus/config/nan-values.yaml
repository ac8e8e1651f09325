schema_version: 1
kind: hardware_profile
name: x
ranges:
  current: {min_ma: .nan, max_ma: .inf}
