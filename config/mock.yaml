# The built-in mock of the paper's setup (LWR joint 5, Sect. VI): lockstep clock, so runs
# are reproducible bit for bit and faster than real time.  One section per node name.
joint_driver:
  ros__parameters:
    clock: lockstep
    inertia: 0.19               # I, kg m^2 (Sect. VI.B)
    damping: 0.0                # b, Nms/rad (b < 0.1, neglected)
    stiffness: 0.0              # k, Nm/rad (no operator)
    period: 0.001               # T, s (1 kHz)
    intrinsic_delay_ticks: 2    # the LWR's own 2 ms loop delay
    initial_position: 0.0
    joint_name: joint5
    position_limit: 1.0         # rad
    velocity_limit: 10.0        # rad/s
    torque_limit: 200.0         # Nm
    command_timeout: 0.5        # s of wall time
    stats_interval: 1.0
virtual_wall:
  ros__parameters:
    stiffness: 2000.0           # K, Nm/rad
    damping: 20.0               # B, Nms/rad
    setpoint: 0.0
    period: 0.001
    torque_limit: 100.0         # the command saturates here (below the driver's brake)
    stiffness_limit: 100000.0
    damping_limit: 100.0
delay_injection:
  ros__parameters:
    delay_ticks: 0
    max_delay_ticks: 20
analysis:
  ros__parameters:
    threshold: 0.02             # 2 % settling band (Sect. IV); 0 = each trial's own
    joint: joint5               # joint picked out of joint_states ("" = the first)
