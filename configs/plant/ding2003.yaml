# Ding, Wexler & Binder-Macleod 2003 force-fatigue model, the published values
# (blueprint), converted from ms to s where the paper uses ms.
schema_version: 1
kind: plant_parameters
model: ding2003
tau_c_s: 0.020
a_rest_n_per_s: 3009.0        # 3.009 N/ms
tau1_rest_s: 0.050957
tau2_s: 0.060
km_rest: 0.103
r0_offset: 1.04               # R0 = Km + 1.04
tau_fat_s: 127.0
alpha_a_per_s2: -0.4          # -4.0e-7 ms^-2
alpha_tau1_per_n: 2.1e-5      # s/s per N: unit-free in time
alpha_km_per_s_n: 1.9e-5      # 1.9e-8 ms^-1 N^-1
# Intensity mapping (Hmed 2018): lambda = ar (tanh(bs (I - Is)) + cr)
intensity_ar: 0.586
intensity_bs_per_ma: 0.026
intensity_is_ma: 63.1
intensity_cr: 0.833
