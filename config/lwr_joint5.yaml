# The paper's hardware setup (Sect. VI): DLR/KUKA LWR joint 5 at 1 kHz, I = 0.19 kg m^2,
# b ~ 0, intrinsic closed-loop delay 2 ms, up to 6 ms of added delay.  Realtime clock:
# the driver ticks on the wall clock like the fieldbus does.
joint_driver:
  ros__parameters:
    clock: realtime
    inertia: 0.19
    damping: 0.0
    stiffness: 0.0
    period: 0.001
    intrinsic_delay_ticks: 2
    initial_position: 0.0
    joint_name: joint5
    position_limit: 1.0
    velocity_limit: 5.0
    torque_limit: 100.0
    command_timeout: 0.05
    stats_interval: 5.0
virtual_wall:
  ros__parameters:
    stiffness: 2000.0
    damping: 20.0
    setpoint: 0.0
    period: 0.001
    torque_limit: 60.0
    stiffness_limit: 20000.0
    damping_limit: 40.0         # stable behaviour needs B < 40 Nms/rad (Sect. VI.A)
delay_injection:
  ros__parameters:
    delay_ticks: 0
    max_delay_ticks: 6          # the paper adds up to 6 ms
analysis:
  ros__parameters:
    threshold: 0.02             # 2 % settling band (Sect. IV); 0 = each trial's own
    joint: joint5               # joint picked out of joint_states ("" = the first)
