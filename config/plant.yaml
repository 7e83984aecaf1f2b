# Simulated plant for hgs_runtime.sim.plant (read by hgs_runtime.configuration.simfiles.load_plant_params).
# Steering column (thesis eq. 2.4, 2.5), linear bicycle model (2.6, 2.7), aligning torque
# (2.8, 2.9). Numbers from Table 4.4 unless marked otherwise. Units are part of each key;
# the loader converts to SI. Unknown keys, wrong types and out-of-range values are errors.

vehicle:
  mass_kg: 1100                               # m
  yaw_inertia_kg_m2: 2940                     # I
  cg_to_front_axle_m: 1.0                     # l_f
  cg_to_rear_axle_m: 1.635                    # l_r
  front_cornering_stiffness_n_per_rad: 53300  # K_f, per tyre (2*K_f per axle in eq. 2.6)
  rear_cornering_stiffness_n_per_rad: 117000  # K_r, per tyre
  speed_kmh: 60                               # v (initial / nominal; Plant.set_speed changes it)

steering:
  column_inertia_kg_m2: 0.11                  # J_s
  column_damping_nm_s_per_rad: 0.57           # B_s
  steering_ratio: 17                          # phi / delta, i.e. K_t = 1/17
  total_trail_m: 0.026                        # E_t, pneumatic + castor trail (Table 4.4 prints "-")
  kingpin_stiffness_nm_per_rad: 48510         # K_s

motor:                                        # not in the thesis: a plausible EPS actuator
  time_constant_ms: 10                        # first-order lag of the applied torque (0 = ideal)
  torque_limit_nm: 6                          # the unit's own clamp (guidance clamps at 5 itself)

sensors:                                      # round to nearest; 0 = unquantised
  driver_torque_resolution_nm: 0.005          # sec. 3.1.2.2
  wheel_angle_resolution_deg: 0.1             # sec. 3.1.2.2
  wheel_rate_resolution_deg_per_s: 2          # scale of EPS_Status.WheelRate in dbc/hgs_eps.dbc
  motor_torque_resolution_nm: 0.05            # scale of EPS_Status.MotorTorque in dbc/hgs_eps.dbc

integration:
  rk4_substeps: 2                             # classical RK4 sub-steps per 1/120 s (see plant.py)
