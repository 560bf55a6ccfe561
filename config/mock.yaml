# The built-in mock of the paper's setup (LWR joint 5, Sect. VI): lockstep clock, so runs
# are reproducible bit for bit and faster than real time.  One section per node name,
# keyed /**/<node>: it applies in any namespace (-r __ns:=/left, the launch files' namespace).
/**/joint_driver:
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
/**/virtual_wall:
  ros__parameters:
    stiffness: 2000.0           # K, Nm/rad
    damping: 20.0               # B, Nms/rad
    setpoint: 0.0
    period: 0.001
    torque_limit: 100.0         # the command saturates here (below the driver's brake)
    stiffness_limit: 100000.0
    damping_limit: 100.0
/**/delay_injection:
  ros__parameters:
    delay_ticks: 0
    max_delay_ticks: 20
/**/analysis:
  ros__parameters:
    threshold: 0.02             # 2 % settling band (Sect. IV); 0 = each trial's own
    joint: joint5               # joint picked out of joint_states ("" = the first)
# The step-excitation experiment (haptic_settle.nodes.experiment), Sect. VI.A protocol.
/**/experiment:
  ros__parameters:
    mode: protocol
    added_delays_ticks: [0]     # paper: 0..6
    damping_list: [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0,
                   14.0, 15.0, 16.0, 17.0, 18.0, 19.0, 20.0, 21.0, 22.0, 23.0, 24.0, 25.0,
                   26.0, 27.0, 28.0, 29.0, 30.0, 31.0, 32.0, 33.0, 34.0, 35.0, 36.0, 37.0,
                   38.0, 39.0, 40.0]
    K_coarse_step: 200.0        # Nm/rad, refined by 20 %
    K_max: 100000.0             # = the wall's stiffness_limit
    # mode: adaptive (haptic_settle.experiment.adaptive) probes the plant, lets the theory predict the
    # optimum of each added delay and searches around it on the measured C*:
    adaptive_probes: 3          # probing trials (scaled parking gains) for the estimate
    safety_margin: 0.1          # test a pair only if +-this (relative) is predicted stable
    patience: 12                # end a delay after this many trials without a better C*
    max_trials_per_delay: 60
    search_step: 0.01           # pattern search: first relative step, halved down to
    search_min_step: 0.0025     # this (the optimal islands are ~0.5 % across)
    tau0: 15.0                  # Nm
    threshold: 0.02
    hold_ticks: 50
    hold_fraction: 0.25
    trial_ticks: 3000
    divergence: 1.5
    rest_tolerance: 1.0e-6      # exact mock: rest to 1e-6 of the step
    period: 0.001
    intrinsic_delay_ticks: 2
    inertia: 0.19               # model for the parking gains
    park_stiffness: 300.0       # Nm/rad: gentle, critically damped parking (B = 2 sqrt(K I));
    park_damping: 15.0          # the fastest-decay default trips the 10 rad/s limit far away;
    # stiffer (1200, 30.2) rests faster at d = 2 but braked once in the protocol (the model:
    # over 10 rad/s moving to K = 40) and is unstable from d = 8; 300, 15 serves d <= 12
    # (docs/benchmarks.md, The paper's protocol on the mock)
    plant_damping: 0.0
    plant_stiffness: 0.0
    bag: lwr_mock_bag
