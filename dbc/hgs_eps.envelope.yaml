# The safe envelope of the reference steering unit (dbc/hgs_eps.dbc): what the independent output
# checker lets reach the motor, whatever the experiment config says. A config's `limits` may only
# tighten it (config.check_within_envelope); a value outside it is refused at load.
#   max torque: the thesis' 5 N·m bound (EPS_Status.MotorTorque reports at most ±6.35 N·m);
#   rates: the shipped limits (config/default.yaml); at them a full 5 N·m takes 1 s to build up
#   and 0.25 s to decay, whatever the ramp times;
#   ramp times: at least 0.25 s each (a ramp of 0 s would be a step of the ramp gain).
envelope:
  max_torque_nm: 5.0
  max_rate_up_nm_per_s: 5.0
  max_rate_down_nm_per_s: 20.0
  min_ramp_in_s: 0.25
  min_ramp_out_s: 0.25
