# Giat/Mizrahi quadriceps model (seed chapters 2-3), issue 26's physiology ON:
# giat-mizrahi.yaml with the force-length curve near extension (fl_b and
# optimal_fibre_length_m: 0 deg at 0.62 of the peak), the slow energy store
# (metabolic.slow) and the long-lasting low-frequency force loss
# (metabolic.low_frequency). Opt-in: the default plant keeps them off until the
# evaluation's documented figures are re-derived on it. Values marked "seed" are
# the lecture notes'; everything else is chosen and says why. docs/plant.md
# has the derivations; tests/test_plant_giat_issue26.py pins the behaviour.
schema_version: 1
kind: plant_parameters
model: giat-mizrahi

recruitment:                 # eq 2.1, normalised: zero below threshold, 1 at saturation
  threshold_ma: 30           # seed 2.2.1: "threshold of nearly 30 mA"
  slope_per_ma: 0.02         # chosen: ~95 % recruited by the ramp's 220 mA top (seed Fig 2.8)
  midpoint_ma: 110
  chronaxie_us: 250          # motor-nerve chronaxie, 100-700 us (Geddes 2004); Lapicque
  reference_width_us: 300    # the width the recruitment curves were taken at (seed 2.3: 0.3 ms)

facilitation:                # derecruitment hysteresis, more force on the way down (seed Fig 2.10)
  gain: 0.4                  # chosen: +40 % per unit of derecruited / (still recruited + 0.2), so
  tau_s: 8.0                 # the loop outlasts the fatigue the 12 s ramp causes; memory of the recent
                             # recruited fraction, forgotten over tau_s (none under a steady train)

activation:                  # eqs 3.18-3.20; constants not printed in the seed, chosen on a grid
  model: B                   # so that the twitch is ~0.19 of the 50 Hz tetanus (human quadriceps
  ap_duration_s: 0.005       # ~0.1-0.25), peaks at ~70 ms (paralysed quadriceps rise ~80 ms, Bickel
  r0_per_s: 15.0             # 2004), 10 Hz is partly fused (46 % ripple), 20 Hz 10 %, 30 Hz 4 %,
  ca_sat: 2.0                # 50 Hz a = 0.88 with < 1 % ripple, and a tetanus relaxes to half in
  vm_per_s: 3.0              # ~0.14 s; dimensionless Ca as in Ma & Zahalak 1991. Seed 3.18:
  km: 0.1                    # action potential 5 ms; model B (seed: predicts best).
  t_atc_s: 0.003
  t_dtc_s: 0.080

musculotendon:               # eqs 3.2-3.6, 3.10-3.13
  force_per_area_n_per_cm2: 40   # seed Table 2.1 after 8 weeks of FES training (pretrained 27, 4 weeks 28):
  pcsa_cm2: 32.0                 # the patient who stands and walks -> F_z = 1280 N (pretrained 28.2 cm2, 760 N)
  optimal_fibre_length_m: 0.087  # rectus femoris fibres ~8-10 cm; chosen with the next two and fl_b so that the
  passive_slack_fibre_length_m: 0.06  # fibres sit on the ascending limb and stimulated force peaks at ~65 deg
  pennation_deg: 14              # rectus femoris (seed 3.2 picks that head)
  tendon_slack_length_m: 0.32    # (quadriceps knee torque peaks at 60-70 deg flexion; docs/plant.md)
  tendon_toe_force_n: 200        # eq 3.2: exponential toe up to 2 % strain, then linear
  tendon_toe_strain: 0.02
  tendon_stiffness_n_per_m: 100000
  passive_ap_n: 2.0              # eq 3.3: resting tendon force 12 N at 0 deg, 109 N at 90 deg
  passive_kpe_per_m: 108
  damping_n_s_per_m: 500         # eq 3.4: small (seed: negligible effect); keeps the ODE non-stiff
  vmax_m_per_s: 1.0              # ~10 fibre lengths per second
  fl_b: [-20.0357, 40.0713, -18.4649]  # eq 3.5: peak 1 at L=1, zero at L=0.72 and 1.28: 0 deg at 0.62 of the peak
  fv_c: [0.0, -0.310, 1.247]         # eq 3.6: fv(-Vmax) = 0, fv(+0.5 Vmax) = 1.5
  c_lmt: {0: 0.952, 30: 0.935, 60: 0.920, 90: 0.901}   # seed Table 3.1
  knee_angle_deg: 0

metabolic:                     # docs/plant.md "Metabolic fatigue and recovery" derives each number
  descriptor: pi_ph            # force factor: pi_ph (fast Pi x slow pH, default) | ph | pi | h2po4
  activation_cost_share: 0.37  # SR Ca pumping share of a contraction's ATP (Bergstrom & Hultman 1988: ~37 %)
  occlusion_force_fraction: 0.3  # perfusion falls linearly to 0 at this fraction of F_z (seed 2.2.2, Sjogaard 1988)
  oxidative_capacity: 0.3      # dose met oxidatively at full perfusion: no H+ build-up below it (critical power)
  reference_frequency_hz: 30   # dose 1 = a fully recruited fibre at 30 Hz (the 3-minute test's train)
  update_s: 0.1                # metabolic grid step (rates <= 0.06 /s: midpoint rule error < 1e-6)
  ph:
    rest: 7.0                  # seed 2.6: 7.1 +/- 0.1
    fatigue:                   # eq 3.7, CORRECTED: printed d3 = -30.001 kept, d2 refitted, d1, d4 re-derived
      {k1: -1.2452071978594499, k2: 0.025, k3: -30.001, k4: 7.790910618754209}
    recovery:                  # rises to rest 7.0, within 0.01 after 37 min (seed: 35-40 min)
      {k1: 1.0, k2: 0.0009164010570050392, k3: 0.0, k4: 6.0}
    force: {d5: 1136.0, d6: -0.0097, d7: 6.0934}   # eq 3.8, seed's d5-d7 unchanged; F_pH = 0.5 at pH 6.546
  pi:                          # inorganic phosphate, mM: rest 5, plateau 31 (chosen, 31P MRS range)
    rest: 5.0
    fatigue: {k1: 71.26487108511922, k2: 0.025, k3: -30.001, k4: -40.264871085119225}  # same time course as pH
    recovery: {k1: -60.0, k2: 0.005555555555555556, k3: 0.0, k4: 65.0}   # PCr resynthesis, tau 90 s
    force: {d5: 1.0, d6: 0.1, d7: 34.34140874715594}  # F_Pi = 0.3 at the plateau
  slow:                        # the slow store (issue 26): force keeps falling past the metabolic plateau
    depletion_tau_s: 1800      # chosen: at dose 1 (fully recruited, 30 Hz) the store empties over 30 min
    recovery_tau_s: 21600      # chosen: refills over hours (glycogen resynthesis takes ~a day)
    floor: 0.4                 # chosen: an empty store leaves 0.4 of the metabolic capacity
  low_frequency:               # long-lasting low-frequency force loss (issue 26): SR Ca release lost
    max_release_loss: 0.25     # chosen: eq 3.19's release falls at most by a quarter
    rate_per_s: 0.0051         # chosen: 0.15 lost after the seed's 3-minute test (dose 1)
    recovery_tau_s: 28800      # chosen: heals over hours (LFF lasts hours to a day: Edwards 1977)
  h2po4_force: {d5: 1.0, d6: 0.1, d7: 25.22791030391044}  # [H2PO4-] from Pi and pH (pK 6.75), descriptor h2po4
  printed_table_3_1:           # as printed: gives pH(0) = 5.83 < d7, i.e. negative force
    {d1: -0.5021, d2: 0.0406, d3: -30.0010, d4: 6.2500, d5: 1136.0, d6: -0.0097, d7: 6.0934}

knee_rig:                      # eq 3.1, chosen adult shank geometry
  r3_m: 0.05                   # knee contact point to patellar tendon insertion (moment arm)
  r4_m: 0.20                   # to the shank centre of mass
  r5_m: 0.42                   # to the ankle (force transducer)
  shank_mass_kg: 3.5
  passive_torque_nm: 0.0
