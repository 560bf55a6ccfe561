# The paper's hardware setup (Sect. VI): DLR/KUKA LWR joint 5 at 1 kHz, I = 0.19 kg m^2,
# b ~ 0, intrinsic closed-loop delay 2 ms, up to 6 ms of added delay.  Realtime clock:
# the driver ticks on the wall clock like the fieldbus does.
/**/joint_driver:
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
/**/virtual_wall:
  ros__parameters:
    stiffness: 2000.0
    damping: 20.0
    setpoint: 0.0
    period: 0.001
    torque_limit: 60.0
    stiffness_limit: 20000.0
    damping_limit: 40.0         # stable behaviour needs B < 40 Nms/rad (Sect. VI.A)
/**/delay_injection:
  ros__parameters:
    delay_ticks: 0
    max_delay_ticks: 6          # the paper adds up to 6 ms
/**/analysis:
  ros__parameters:
    threshold: 0.02             # 2 % settling band (Sect. IV); 0 = each trial's own
    joint: joint5               # joint picked out of joint_states ("" = the first)
# The step-excitation experiment on the robot (Sect. VI.A): dampings 0..40 Nms/rad,
# K steps of 200 Nm/rad refined by 20 %, 15 Nm steps, added delays 0..6 ms.
/**/experiment:
  ros__parameters:
    mode: protocol
    added_delays_ticks: [0, 1, 2, 3, 4, 5, 6]
    damping_list: [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0,
                   14.0, 15.0, 16.0, 17.0, 18.0, 19.0, 20.0, 21.0, 22.0, 23.0, 24.0, 25.0,
                   26.0, 27.0, 28.0, 29.0, 30.0, 31.0, 32.0, 33.0, 34.0, 35.0, 36.0, 37.0,
                   38.0, 39.0, 40.0]
    K_coarse_step: 200.0
    K_max: 20000.0              # = the wall's stiffness_limit
    # mode: adaptive (haptic_settle.experiment.adaptive) probes the plant, lets the theory predict the
    # optimum of each added delay and searches around it on the measured C*:
    adaptive_probes: 3          # probing trials (scaled parking gains) for the estimate
    safety_margin: 0.3          # test a pair only if +-this (relative) is predicted stable;
                                # wider than the mock's: the robot's region is smaller
    patience: 12                # end a delay after this many trials without a better C*
    max_trials_per_delay: 60
    search_step: 0.01           # pattern search: first relative step, halved down to
    search_min_step: 0.0025     # this (the optimal islands are ~0.5 % across)
    tau0: 15.0
    threshold: 0.02
    hold_ticks: 50
    hold_fraction: 0.25
    trial_ticks: 2000
    divergence: 1.5
    rest_tolerance: 1.0e-3      # sensor noise and friction: rest to 0.1 % of the step
    period: 0.001
    intrinsic_delay_ticks: 2
    inertia: 0.19
    # The robot's stable region is 1/3..1/2 of the model's (Sect. VI.C): park with
    # gains well inside it rather than the model's fastest-decay gains, and gentle:
    # critically damped (B = 2 sqrt(K I)), so that parking at -tau0/K for the smallest
    # K of the protocol (0.375 rad away at K = 40) peaks near 3 rad/s, under the 5 rad/s
    # velocity limit.  Not yet validated on the hardware.
    park_stiffness: 100.0
    park_damping: 9.0
    bag: lwr_joint5_bag
