# Leg mechanics for standing and stepping in a walker (chosen, documented in docs/plant.md).
schema_version: 2
kind: leg_parameters
body_mass_kg: 70
walker_share: 0.3              # fraction of body weight the arms put on the walker
shank_length_m: 0.45           # knee to floor contact
quad_moment_arm_m: 0.05        # patellar tendon (= knee rig r3)
posture_offset_deg: 5          # centre of mass a little behind the knee: standing needs torque
knee_inertia_kg_m2: 2.5        # body above the knee rotating about it (effective)
knee_damping_nm_s_per_rad: 15  # joint and soft tissue
extension_stop_nm_per_rad: 800 # locked knee: passive hyperextension stop...
extension_stop_damping_nm_s_per_rad: 150   # ...an inelastic contact, not a spring
extension_stop_deg: 0          # where the stop engages (the knee's end of range; < 0 = hyperextended)
knee_stiffness_nm_per_rad: 5   # passive elastic moment towards the neutral angle (capsule, passive muscle)
knee_neutral_deg: 0            # angle of zero passive elastic moment
buckle_angle_deg: 30           # knee flexion beyond this while loaded = the knee buckled
load_transfer_s: 0.4           # after a swing the landing leg takes its share over this time
# Standing physiology (issue 26 item 4, sim/standing_physiology.py; sources in docs/plant.md).
# The median patient: each virtual patient scales rates and strengths (sim/population.py).
c_posture_per_min: 0.5         # how often he hangs forward into the C-posture (Kralj et al. 1986)
c_posture_hold_s: 20           # mean time he hangs there (exponential)
c_posture_offset_deg: 3        # centre of mass in front of the knee there: the knee locks passively
posture_switch_s: 1.5          # a lean forward or back takes this long
arm_max_share: 0.8             # the most body weight the arms can put on the walker
arm_delay_ms: 200              # the arms' reaction to a knee that gives (150-250 ms)
arm_deadband_deg: 0.5          # knee flexion the arms do not react to
arm_full_deg: 3                # flexion at which they push with all their strength
arm_per_deg_s: 0.05            # push per deg/s of flexion velocity (fraction of full)
arm_tau_s: 0.1                 # arm force build-up
arm_endurance_s: 30            # a full push tires the arms with this time constant...
arm_recovery_s: 60             # ...and they recover at rest with this one
load_ramp_min_s: 0.3           # a weight shift reaches the legs over 0.3-1 s
load_ramp_max_s: 1.0
spasms_per_min: 0.1            # extension spasms per leg (SCI spasticity)
spasm_min_s: 0.5
spasm_max_s: 3.0
spasm_force_n: 100             # peak extra quadriceps force of a spasm
