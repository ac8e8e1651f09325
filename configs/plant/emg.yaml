# Surface EMG of a stimulated muscle (seed 2.3-2.4, eq 2.2, eq 3.16).
schema_version: 1
kind: emg_parameters
sample_rate_hz: 10000
mwave_ptp_mv: 5.0              # CMAP peak-to-peak, unfatigued, fully recruited (chosen)
mwave_latency_ms: 4.0          # onset of the M-wave after the pulse onset
mwave_duration_ms: 8.0         # unfatigued; widens as conduction slows with fatigue
widening_per_fatigue: 0.6      # duration x (1 + 0.6 (1 - normalised force)) (seed 3.8: CV slowing)
ptp_force_a: 1.0               # eq 2.2: PTP/PTP0 = a (F/F0)^b (chosen; seed fits per patient)
ptp_force_b: 0.5
potentiation_c1: 0.05          # eq 3.16 rise terms: 1 - c1 exp(-t/tau1) - c2 exp(-t/tau2),
potentiation_tau1_s: 0.3       # normalised to 1 at the first pulse: an early PTP elevation of
potentiation_c2: 0.12          # ~14 % (post-tetanic potentiation, seed 2.4)
potentiation_tau2_s: 8.0
bout_gap_s: 2.0                # a pause longer than this starts a new bout (potentiation restarts)
artefact_ratio: 1000           # raw stimulus artefact / M-wave PTP (seed 2.3: three orders)
artefact_reference_ma: 120     # artefact scales with current, ratio holds at this current
repolarisation_ms: 0.5         # transient after the pulse (seed 2.3)
suppressor_blank_ms: 1.0       # hardware suppressor grounds the input from pulse onset (seed 2.3)
residual_mv: 3.0               # residual tail after the suppressor (seed Fig 2.14) at...
residual_reference_kohm: 5.0   # ...this skin-electrode impedance; scales with impedance
residual_tau_ms: 0.55          # < 1 % after 3 ms (seed: recovery time < 3 ms)
electrode_impedance_kohm: 5.0
noise_uv_rms: 20.0
