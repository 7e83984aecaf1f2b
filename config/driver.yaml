# Simulated driver for hgs_runtime.sim.driver (read by hgs_runtime.configuration.simfiles.load_driver_params).
# Two-point visual part (thesis sec. 2.3, eq. 4.2, 4.3; Table 4.3) and neuromuscular part
# (sec. 2.4.3; Tables 4.4, 4.5). Gains are SI: target wheel angle phi' in rad from e_y in m,
# e_theta in rad; neuromuscular gains in N m/rad. Times carry their unit in the key.
# Unknown keys, wrong types and out-of-range values are errors.

conditions:
  normal:                       # Table 4.3, "Normal"
    a1: 0.1                     # rad/m        on e_y (near point)
    a2: 0.05                    # rad/(m s)    on the integral of e_y
    a3: 0.0                     # rad s/m      on de_y/dt (Table 4.3 "-")
    a4: 3.7                     # rad/rad      on e_theta (far point)
    processing_delay_s: 0.1     # t_p
    near_lookahead_s: 0.3       # t_n
    far_lookahead_s: 1.0        # t_f
  low_visibility:               # Table 4.3, "Low visibility": no far point
    a1: 0.1
    a2: 0.05
    a3: 0.3
    a4: 0.0
    processing_delay_s: 0.1
    near_lookahead_s: 0.3
    far_lookahead_s: null
  declined_attention:           # Table 4.3, "Declined visual attention" (fatigue)
    a1: 0.1
    a2: 0.05
    a3: 0.0
    a4: 3.7
    processing_delay_s: 0.5
    near_lookahead_s: 0.3
    far_lookahead_s: 1.0
  hands_off:                    # driver torque identically 0
    hands_off: true

neuromuscular:
  k_d_manual: 3.8               # K_d, N m/rad, manual driving (Table 4.4)
  k_d_assisted: 3.2             # K_d while guidance is on (Table 4.5)
  k_hf: 0.5                     # K_hf, reaction to the guidance torque (0 = full reliance)
  k_nms: 1.0                    # K_nms, reflex gain, N m/rad
  t_nms_s: 0.1                  # t_nms

derivative_filter_s: 0.0        # low-pass on the backward difference of e_y (0 = none)

pulse:                          # sec. 4.3.1.3: imitation of a driver error on the straight
  enabled: false
  magnitude_nm: 1.0
  duration_s: 2.0
  start_station_m: 500.0        # or start_time_s; the thesis gives no position (mid-straight here)
