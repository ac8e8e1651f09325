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
  max_force_n: 385.26
  residual_force_n: 90.07
  force_impulse_n_s: 23735.3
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
  max_force_n: 398.91
  residual_force_n: 94.06
  force_impulse_n_s: 24740.7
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
  max_force_n: 395.47
  residual_force_n: 93.06
  force_impulse_n_s: 24490.2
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
  max_force_n: 405.44
  residual_force_n: 96.16
  force_impulse_n_s: 25271.1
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
  max_force_n: 408.23
  residual_force_n: 96.96
  force_impulse_n_s: 25470.4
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
  max_force_n: 396.7
  residual_force_n: 93.44
  force_impulse_n_s: 24583.6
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
  max_force_n: 405.5
  residual_force_n: 96.15
  force_impulse_n_s: 25266.3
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
  max_force_n: 406.16
  residual_force_n: 96.27
  force_impulse_n_s: 25295.4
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
  max_force_n: 415.75
  residual_force_n: 99.26
  force_impulse_n_s: 26046.6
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
  max_force_n: 401.94
  residual_force_n: 95.05
  force_impulse_n_s: 24990.5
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
  max_force_n: 415.15
  residual_force_n: 98.85
  force_impulse_n_s: 25939.2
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
  max_force_n: 408.93
  residual_force_n: 97.23
  force_impulse_n_s: 25538.1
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
  max_force_n: 412.76
  residual_force_n: 98.14
  force_impulse_n_s: 25760.6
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
  max_force_n: 403.63
  residual_force_n: 95.48
  force_impulse_n_s: 25097.5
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
  max_force_n: 410.44
  residual_force_n: 97.61
  force_impulse_n_s: 25632.5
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
  max_force_n: 413.71
  residual_force_n: 98.73
  force_impulse_n_s: 25915.1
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
  max_force_n: 411.11
  residual_force_n: 97.92
  force_impulse_n_s: 25713.5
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
  max_force_n: 414.62
  residual_force_n: 98.74
  force_impulse_n_s: 25911.6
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
  max_force_n: 401.99
  residual_force_n: 95.06
  force_impulse_n_s: 24993.7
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
  max_force_n: 438.41
  residual_force_n: 106.11
  force_impulse_n_s: 27747.6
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
  max_force_n: 420.66
  residual_force_n: 100.82
  force_impulse_n_s: 26435.4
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
  max_force_n: 436.57
  residual_force_n: 105.59
  force_impulse_n_s: 27619.5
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
  max_force_n: 453.06
  residual_force_n: 110.97
  force_impulse_n_s: 28950.9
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
  max_force_n: 428.91
  residual_force_n: 103.16
  force_impulse_n_s: 27014.4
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
  max_force_n: 416.97
  residual_force_n: 99.53
  force_impulse_n_s: 26111.2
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
  max_force_n: 425.19
  residual_force_n: 102.05
  force_impulse_n_s: 26740.5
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
  max_force_n: 443.94
  residual_force_n: 107.94
  force_impulse_n_s: 28199.9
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
  max_force_n: 448.78
  residual_force_n: 109.42
  force_impulse_n_s: 28564.8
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
  max_force_n: 431.3
  residual_force_n: 104.02
  force_impulse_n_s: 27229.9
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
  max_force_n: 479.58
  residual_force_n: 119.58
  force_impulse_n_s: 31056.3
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
  max_force_n: 460.17
  residual_force_n: 113.16
  force_impulse_n_s: 29485.9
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
  max_force_n: 485.51
  residual_force_n: 121.74
  force_impulse_n_s: 31585.1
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
  max_force_n: 486.3
  residual_force_n: 121.98
  force_impulse_n_s: 31644.1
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
  max_force_n: 471.06
  residual_force_n: 116.8
  force_impulse_n_s: 30379.3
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
  max_force_n: 507.78
  residual_force_n: 129.41
  force_impulse_n_s: 33435.9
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
  max_force_n: 474.18
  residual_force_n: 117.75
  force_impulse_n_s: 30609.1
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
  max_force_n: 522.88
  residual_force_n: 135.0
  force_impulse_n_s: 34778.8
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
  max_force_n: 507.74
  residual_force_n: 129.34
  force_impulse_n_s: 33419.1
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
  max_force_n: 530.51
  residual_force_n: 137.82
  force_impulse_n_s: 35452.5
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
  max_force_n: 490.33
  residual_force_n: 123.2
  force_impulse_n_s: 31933.5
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
  max_force_n: 507.64
  residual_force_n: 129.35
  force_impulse_n_s: 33422.5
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
  max_force_n: 523.51
  residual_force_n: 135.42
  force_impulse_n_s: 34884.7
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
  max_force_n: 533.2
  residual_force_n: 138.78
  force_impulse_n_s: 35679.2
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
  max_force_n: 510.78
  residual_force_n: 130.61
  force_impulse_n_s: 33726.6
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
  max_force_n: 536.05
  residual_force_n: 139.92
  force_impulse_n_s: 35949.9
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
  max_force_n: 547.08
  residual_force_n: 144.26
  force_impulse_n_s: 36979.4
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
  max_force_n: 558.75
  residual_force_n: 148.9
  force_impulse_n_s: 38072.8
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
  max_force_n: 541.25
  residual_force_n: 142.08
  force_impulse_n_s: 36467.4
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
  max_force_n: 559.4
  residual_force_n: 149.44
  force_impulse_n_s: 38205.8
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
  max_force_n: 579.29
  residual_force_n: 157.48
  force_impulse_n_s: 40079.2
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
  max_force_n: 566.96
  residual_force_n: 152.44
  force_impulse_n_s: 38907.8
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
  max_force_n: 568.05
  residual_force_n: 152.8
  force_impulse_n_s: 38988.0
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
  max_force_n: 577.28
  residual_force_n: 156.31
  force_impulse_n_s: 39798.8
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
  max_force_n: 568.93
  residual_force_n: 153.29
  force_impulse_n_s: 39107.5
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
  max_force_n: 588.49
  residual_force_n: 161.36
  force_impulse_n_s: 40975.9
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
  max_force_n: 568.64
  residual_force_n: 153.13
  force_impulse_n_s: 39068.9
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
  max_force_n: 579.15
  residual_force_n: 157.32
  force_impulse_n_s: 40037.6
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
  max_force_n: 564.08
  residual_force_n: 151.08
  force_impulse_n_s: 38584.5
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
  max_force_n: 558.45
  residual_force_n: 148.56
  force_impulse_n_s: 37986.2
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
  max_force_n: 549.76
  residual_force_n: 145.41
  force_impulse_n_s: 37253.0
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
  max_force_n: 570.99
  residual_force_n: 153.97
  force_impulse_n_s: 39260.6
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
  max_force_n: 570.17
  residual_force_n: 153.73
  force_impulse_n_s: 39208.5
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
  max_force_n: 551.72
  residual_force_n: 146.2
  force_impulse_n_s: 37440.3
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
  max_force_n: 554.17
  residual_force_n: 147.01
  force_impulse_n_s: 37625.9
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
  max_force_n: 565.73
  residual_force_n: 151.69
  force_impulse_n_s: 38724.8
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
  max_force_n: 558.96
  residual_force_n: 149.09
  force_impulse_n_s: 38119.0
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
  max_force_n: 566.3
  residual_force_n: 151.97
  force_impulse_n_s: 38792.1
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
  max_force_n: 555.07
  residual_force_n: 147.51
  force_impulse_n_s: 37749.3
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
  max_force_n: 569.37
  residual_force_n: 153.31
  force_impulse_n_s: 39108.2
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
  max_force_n: 550.12
  residual_force_n: 145.36
  force_impulse_n_s: 37235.8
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
  max_force_n: 561.89
  residual_force_n: 150.16
  force_impulse_n_s: 38368.3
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
  max_force_n: 569.11
  residual_force_n: 153.16
  force_impulse_n_s: 39071.0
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
  max_force_n: 559.36
  residual_force_n: 149.18
  force_impulse_n_s: 38140.1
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
  max_force_n: 560.84
  residual_force_n: 149.72
  force_impulse_n_s: 38263.4
  max_ptp_mv: 5.5308
