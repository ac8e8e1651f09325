# Training progress of the patient of demo-patient.yaml: one progress test per
# quadriceps per session (stimulator/record/progress.py has the protocol and what
# each figure means). Written by fes progress --record-test and the console;
# the profile itself is never rewritten.
schema_version: 1
kind: training_progress
patient_id: demo-001
training_start: '2024-01-08'
note: 'Simulated, not measured: the demo patient''s 12 weeks of FES training on the
  plant''s Table 2.1 training states (tools/demo_history.py says what changes). Its
  dates keep the schedule only: they are shown moved by whole weeks to end just before
  the patient''s first real test (or today).'
simulated: true
tests:
- date: '2024-01-08'
  session: 1
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 0.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 434.61
  residual_force_n: 104.05
  force_impulse_n_s: 26335.7
  max_ptp_mv: 5.2112
- date: '2024-01-08'
  session: 1
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 0.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 452.2
  residual_force_n: 108.78
  force_impulse_n_s: 27505.7
  max_ptp_mv: 5.2902
- date: '2024-01-10'
  session: 2
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 0.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 447.74
  residual_force_n: 107.59
  force_impulse_n_s: 27213.1
  max_ptp_mv: 4.978
- date: '2024-01-10'
  session: 2
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 0.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 460.68
  residual_force_n: 111.24
  force_impulse_n_s: 28120.6
  max_ptp_mv: 4.5924
- date: '2024-01-12'
  session: 3
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 0.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 464.33
  residual_force_n: 112.19
  force_impulse_n_s: 28354.4
  max_ptp_mv: 5.0017
- date: '2024-01-12'
  session: 3
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 0.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 449.34
  residual_force_n: 108.03
  force_impulse_n_s: 27321.7
  max_ptp_mv: 5.2687
- date: '2024-01-15'
  session: 4
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 1.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 460.76
  residual_force_n: 111.23
  force_impulse_n_s: 28115.4
  max_ptp_mv: 4.9101
- date: '2024-01-15'
  session: 4
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 1.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 461.62
  residual_force_n: 111.38
  force_impulse_n_s: 28151.3
  max_ptp_mv: 4.6958
- date: '2024-01-17'
  session: 5
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 1.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 474.2
  residual_force_n: 114.92
  force_impulse_n_s: 29027.8
  max_ptp_mv: 5.1082
- date: '2024-01-17'
  session: 5
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 1.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 456.13
  residual_force_n: 109.93
  force_impulse_n_s: 27794.1
  max_ptp_mv: 5.0438
- date: '2024-01-19'
  session: 6
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 1.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 473.4
  residual_force_n: 114.47
  force_impulse_n_s: 28907.7
  max_ptp_mv: 4.5326
- date: '2024-01-19'
  session: 6
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 1.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 465.24
  residual_force_n: 112.5
  force_impulse_n_s: 28431.4
  max_ptp_mv: 4.9965
- date: '2024-01-22'
  session: 7
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 2.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 470.26
  residual_force_n: 113.62
  force_impulse_n_s: 28698.1
  max_ptp_mv: 4.8223
- date: '2024-01-22'
  session: 7
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 2.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 458.33
  residual_force_n: 110.45
  force_impulse_n_s: 27920.4
  max_ptp_mv: 5.2942
- date: '2024-01-24'
  session: 8
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 2.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 467.22
  residual_force_n: 112.96
  force_impulse_n_s: 28543.3
  max_ptp_mv: 4.6735
- date: '2024-01-24'
  session: 8
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 2.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 471.51
  residual_force_n: 114.27
  force_impulse_n_s: 28870.7
  max_ptp_mv: 4.8909
- date: '2024-01-26'
  session: 9
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 2.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 468.1
  residual_force_n: 113.32
  force_impulse_n_s: 28635.0
  max_ptp_mv: 5.2062
- date: '2024-01-26'
  session: 9
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 2.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 472.7
  residual_force_n: 114.32
  force_impulse_n_s: 28873.5
  max_ptp_mv: 4.7921
- date: '2024-01-29'
  session: 10
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 3.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 456.2
  residual_force_n: 109.94
  force_impulse_n_s: 27796.8
  max_ptp_mv: 5.2247
- date: '2024-01-29'
  session: 10
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 3.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 504.34
  residual_force_n: 123.1
  force_impulse_n_s: 31031.5
  max_ptp_mv: 4.7483
- date: '2024-01-31'
  session: 11
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 3.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 480.67
  residual_force_n: 116.75
  force_impulse_n_s: 29481.0
  max_ptp_mv: 5.5208
- date: '2024-01-31'
  session: 11
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 3.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 501.86
  residual_force_n: 122.47
  force_impulse_n_s: 30878.6
  max_ptp_mv: 4.9684
- date: '2024-02-02'
  session: 12
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 3.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 524.17
  residual_force_n: 128.86
  force_impulse_n_s: 32449.9
  max_ptp_mv: 5.3353
- date: '2024-02-02'
  session: 12
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 3.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 28.2
  moment_arm_m: 0.0273
  max_force_n: 491.62
  residual_force_n: 119.57
  force_impulse_n_s: 30166.6
  max_ptp_mv: 4.9471
- date: '2024-02-05'
  session: 13
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 4.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 475.79
  residual_force_n: 115.25
  force_impulse_n_s: 29104.4
  max_ptp_mv: 5.3336
- date: '2024-02-05'
  session: 13
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 4.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 486.67
  residual_force_n: 118.25
  force_impulse_n_s: 29843.0
  max_ptp_mv: 5.2569
- date: '2024-02-07'
  session: 14
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 4.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 511.8
  residual_force_n: 125.26
  force_impulse_n_s: 31563.1
  max_ptp_mv: 5.3933
- date: '2024-02-07'
  session: 14
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 4.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 518.35
  residual_force_n: 127.04
  force_impulse_n_s: 31996.6
  max_ptp_mv: 5.6561
- date: '2024-02-09'
  session: 15
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 4.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 494.81
  residual_force_n: 120.57
  force_impulse_n_s: 30416.6
  max_ptp_mv: 5.0917
- date: '2024-02-09'
  session: 15
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 4.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 560.81
  residual_force_n: 139.21
  force_impulse_n_s: 34961.7
  max_ptp_mv: 5.5745
- date: '2024-02-12'
  session: 16
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 5.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 533.9
  residual_force_n: 131.5
  force_impulse_n_s: 33087.5
  max_ptp_mv: 5.469
- date: '2024-02-12'
  session: 16
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 5.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 569.13
  residual_force_n: 141.77
  force_impulse_n_s: 35590.5
  max_ptp_mv: 5.5722
- date: '2024-02-14'
  session: 17
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 5.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 570.24
  residual_force_n: 142.07
  force_impulse_n_s: 35661.7
  max_ptp_mv: 5.5677
- date: '2024-02-14'
  session: 17
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 5.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 548.94
  residual_force_n: 135.85
  force_impulse_n_s: 34150.0
  max_ptp_mv: 5.3392
- date: '2024-02-16'
  session: 18
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 5.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 600.84
  residual_force_n: 151.03
  force_impulse_n_s: 37820.9
  max_ptp_mv: 5.7621
- date: '2024-02-16'
  session: 18
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 5.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 553.28
  residual_force_n: 137.01
  force_impulse_n_s: 34426.7
  max_ptp_mv: 5.1683
- date: '2024-02-19'
  session: 19
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 6.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 622.76
  residual_force_n: 157.77
  force_impulse_n_s: 39443.7
  max_ptp_mv: 5.6683
- date: '2024-02-19'
  session: 19
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 6.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 600.79
  residual_force_n: 150.96
  force_impulse_n_s: 37801.7
  max_ptp_mv: 5.0027
- date: '2024-02-21'
  session: 20
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 6.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 633.97
  residual_force_n: 161.19
  force_impulse_n_s: 40263.0
  max_ptp_mv: 5.5713
- date: '2024-02-21'
  session: 20
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 6.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 575.93
  residual_force_n: 143.56
  force_impulse_n_s: 36013.3
  max_ptp_mv: 5.36
- date: '2024-02-23'
  session: 21
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 6.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 600.65
  residual_force_n: 150.96
  force_impulse_n_s: 37804.0
  max_ptp_mv: 5.6457
- date: '2024-02-23'
  session: 21
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 6.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 623.67
  residual_force_n: 158.24
  force_impulse_n_s: 39566.1
  max_ptp_mv: 5.1101
- date: '2024-02-26'
  session: 22
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 7.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 637.94
  residual_force_n: 162.36
  force_impulse_n_s: 40540.0
  max_ptp_mv: 5.153
- date: '2024-02-26'
  session: 22
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 7.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 605.17
  residual_force_n: 152.45
  force_impulse_n_s: 38167.3
  max_ptp_mv: 5.1311
- date: '2024-02-28'
  session: 23
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 7.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 642.15
  residual_force_n: 163.72
  force_impulse_n_s: 40868.0
  max_ptp_mv: 5.146
- date: '2024-02-28'
  session: 23
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 7.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 658.6
  residual_force_n: 168.97
  force_impulse_n_s: 42123.2
  max_ptp_mv: 5.3717
- date: '2024-03-01'
  session: 24
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 7.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 676.21
  residual_force_n: 174.61
  force_impulse_n_s: 43463.5
  max_ptp_mv: 5.1823
- date: '2024-03-01'
  session: 24
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 7.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 31.6
  moment_arm_m: 0.0273
  max_force_n: 649.88
  residual_force_n: 166.31
  force_impulse_n_s: 41494.1
  max_ptp_mv: 5.3575
- date: '2024-03-04'
  session: 25
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 8.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 677.2
  residual_force_n: 175.2
  force_impulse_n_s: 43618.2
  max_ptp_mv: 5.0634
- date: '2024-03-04'
  session: 25
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 8.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 707.76
  residual_force_n: 185.04
  force_impulse_n_s: 45934.6
  max_ptp_mv: 5.5797
- date: '2024-03-06'
  session: 26
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 8.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 688.74
  residual_force_n: 178.88
  force_impulse_n_s: 44484.6
  max_ptp_mv: 5.5479
- date: '2024-03-06'
  session: 26
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 8.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 690.42
  residual_force_n: 179.33
  force_impulse_n_s: 44586.3
  max_ptp_mv: 5.0612
- date: '2024-03-08'
  session: 27
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 8.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 704.64
  residual_force_n: 183.68
  force_impulse_n_s: 45597.7
  max_ptp_mv: 5.243
- date: '2024-03-08'
  session: 27
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 8.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 691.76
  residual_force_n: 179.9
  force_impulse_n_s: 44729.5
  max_ptp_mv: 5.4928
- date: '2024-03-11'
  session: 28
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 9.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 722.1
  residual_force_n: 189.79
  force_impulse_n_s: 47048.2
  max_ptp_mv: 5.3576
- date: '2024-03-11'
  session: 28
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 9.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 691.32
  residual_force_n: 179.72
  force_impulse_n_s: 44683.2
  max_ptp_mv: 5.5204
- date: '2024-03-13'
  session: 29
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 9.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 707.53
  residual_force_n: 184.86
  force_impulse_n_s: 45886.4
  max_ptp_mv: 5.5515
- date: '2024-03-13'
  session: 29
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 9.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 684.33
  residual_force_n: 177.25
  force_impulse_n_s: 44091.8
  max_ptp_mv: 5.5107
- date: '2024-03-15'
  session: 30
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 9.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 675.76
  residual_force_n: 174.23
  force_impulse_n_s: 43363.6
  max_ptp_mv: 5.4198
- date: '2024-03-15'
  session: 30
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 9.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 662.63
  residual_force_n: 170.34
  force_impulse_n_s: 42454.6
  max_ptp_mv: 5.0107
- date: '2024-03-18'
  session: 31
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 10.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 694.93
  residual_force_n: 180.76
  force_impulse_n_s: 44923.9
  max_ptp_mv: 5.3312
- date: '2024-03-18'
  session: 31
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 10.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 693.67
  residual_force_n: 180.46
  force_impulse_n_s: 44856.4
  max_ptp_mv: 5.2374
- date: '2024-03-20'
  session: 32
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 10.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 665.58
  residual_force_n: 171.3
  force_impulse_n_s: 42683.5
  max_ptp_mv: 5.1183
- date: '2024-03-20'
  session: 32
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 10.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 669.28
  residual_force_n: 172.31
  force_impulse_n_s: 42916.2
  max_ptp_mv: 5.2406
- date: '2024-03-22'
  session: 33
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 10.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 686.87
  residual_force_n: 178.01
  force_impulse_n_s: 44266.8
  max_ptp_mv: 6.0943
- date: '2024-03-22'
  session: 33
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 10.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 676.53
  residual_force_n: 174.81
  force_impulse_n_s: 43516.8
  max_ptp_mv: 5.552
- date: '2024-03-25'
  session: 34
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 11.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 687.74
  residual_force_n: 178.34
  force_impulse_n_s: 44348.1
  max_ptp_mv: 5.6506
- date: '2024-03-25'
  session: 34
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 11.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 670.64
  residual_force_n: 172.9
  force_impulse_n_s: 43063.1
  max_ptp_mv: 5.4448
- date: '2024-03-27'
  session: 35
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 11.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 692.44
  residual_force_n: 179.96
  force_impulse_n_s: 44735.3
  max_ptp_mv: 5.6475
- date: '2024-03-27'
  session: 35
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 11.3'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 663.18
  residual_force_n: 170.32
  force_impulse_n_s: 42439.5
  max_ptp_mv: 5.9441
- date: '2024-03-29'
  session: 36
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 11.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 681.0
  residual_force_n: 176.14
  force_impulse_n_s: 43826.7
  max_ptp_mv: 5.1327
- date: '2024-03-29'
  session: 36
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 11.6'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 692.04
  residual_force_n: 179.78
  force_impulse_n_s: 44690.9
  max_ptp_mv: 5.8196
- date: '2024-04-01'
  session: 37
  channel: 1
  role: quad_l
  source: 'simulated: tools/demo_history.py (seed 2024), training week 12.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 677.15
  residual_force_n: 174.94
  force_impulse_n_s: 43544.7
  max_ptp_mv: 5.3547
- date: '2024-04-01'
  session: 37
  channel: 2
  role: quad_r
  source: 'simulated: tools/demo_history.py (seed 2024), training week 12.0'
  current_ma: 220.0
  frequency_hz: 30.0
  pulse_width_us: 300
  duration_s: 180.0
  knee_angle_deg: 0.0
  pcsa_cm2: 32.0
  moment_arm_m: 0.0273
  max_force_n: 679.39
  residual_force_n: 175.6
  force_impulse_n_s: 43698.2
  max_ptp_mv: 5.5308
