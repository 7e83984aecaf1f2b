# Resolved configuration of this trial, written by the recorder: the preset is
# already merged in and every path is absolute. `hgs replay TRIAL` loads it as it
# is (without merging the preset again); load_config() reads it too.
base: null
rate_hz: 120.0
course: ../../../../config/courses/chapter4.yaml
preset: hg-normal
bus:
  interface: virtual
  channel: hgs
  bitrate: null
  fd: false
  receive_own_messages: false
  options: {}
protocol:
  dbc: ../../../../dbc/hgs_eps.dbc
  messages:
    EPS_Status: {counter: Counter, crc: CRC}
    SIM_VehiclePose: {sequence: Seq, crc: CRC}
    SIM_VehicleMotion: {sequence: Seq, crc: CRC}
    HGS_TorqueCommand: {counter: Counter, crc: CRC}
    HGS_Status: {counter: Counter}
    HGS_Control: {counter: Counter, crc: CRC}
  signals:
    steering: {driver_torque: EPS_Status.DriverTorque, wheel_angle: EPS_Status.WheelAngle,
      wheel_rate: EPS_Status.WheelRate, motor_torque: EPS_Status.MotorTorque, unit_state: EPS_Status.UnitState}
    vehicle: {x: SIM_VehiclePose.PosX, y: SIM_VehiclePose.PosY, yaw: SIM_VehicleMotion.Yaw,
      speed: SIM_VehicleMotion.Speed, yaw_rate: SIM_VehicleMotion.YawRate, turn_signal: SIM_VehicleMotion.TurnSignal}
    command: {torque_request: HGS_TorqueCommand.TorqueRequest, enable: HGS_TorqueCommand.Enable}
    status: {state: HGS_Status.State, fault_code: HGS_Status.FaultCode, e_y: HGS_Status.LaneErrorY,
      e_theta: HGS_Status.LaneErrorTheta, late_cycles: HGS_Status.LateCycles, missed_cycles: HGS_Status.MissedCycles}
    control: {enable_request: HGS_Control.EnableRequest, preset: HGS_Control.Preset,
      fault_reset: HGS_Control.FaultReset}
  unit_overrides: {}
  unit_state_ready: [1, 2]
  unit_state_fault: [3]
  turn_signal_active: [1, 2, 3]
  max_counter_step: 1
lane_errors: {near_time_s: 0.3, far_time_s: 0.7, movement_direction: yaw, max_course_offset_m: 20.0}
guidance:
  gains: {k1: 0.25, a1: 1.9, a2: 0.05, a3: 38.0, a4: 1.9}
  derivative_time_constant_s: 0.05
  max_derivative_dt_s: 0.1
limits: {max_torque_nm: 5.0, rate_up_nm_per_s: 5.0, rate_down_nm_per_s: 20.0, ramp_in_s: 1.0,
  ramp_out_s: 0.5}
watchdog: {stale_periods: 3.0, invalid_window_frames: 10, invalid_frames_to_fault: 3,
  lane_change_margin_m: 0.3, lane_change_rearm_s: 1.0, turn_signal_inhibits: true,
  min_speed_mps: 2.0, deadline_miss_window_cycles: 120, deadline_misses_to_fault: 3,
  late_threshold_s: 0.002, enable_on_start: true, control_timeout_s: 1.0, foreign_command_faults: true}
control:
  presets: [manual, hg-normal, hg-strong, automated]
live: {spin_s: 0.001, gc: freeze, gil_switch_interval_s: 0.0005, sched_fifo_priority: null,
  cpu_affinity: null, duration_s: null, shutdown_ramp_s: 0.5, status_every: 1}
sim: {plant: ../../../../config/plant.yaml, driver: ../../../../config/driver.yaml,
  condition: declined-attention, pulse: true, pulse_start_s: 0.5, emulate: true, duration_s: 60.0,
  start_offset_m: 0.6, unit_command_timeout_s: 0.05}
