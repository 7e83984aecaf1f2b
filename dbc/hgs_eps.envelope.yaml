# The safe envelope of the reference steering unit (dbc/hgs_eps.dbc): what the independent output
# checker lets reach the motor, whatever the experiment config says. A config's `limits` may only
# tighten it (config.check_within_envelope); a value outside it is refused at load.
#   max torque: the thesis' 5 N·m bound (EPS_Status.MotorTorque reports at most ±6.35 N·m);
#   rates and ramp times: the shipped limits (config/default.yaml).
envelope:
  max_torque_nm: 5.0
  max_rate_up_nm_per_s: 5.0
  max_rate_down_nm_per_s: 20.0
  min_ramp_in_s: 1.0
  min_ramp_out_s: 0.5
