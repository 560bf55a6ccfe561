# The haptic loop on a ros2_control robot: joint_state_broadcaster publishes
# /joint_states for every joint, a forward_command_controller with the effort interface
# (here named effort_controller, joints shoulder, joint5, wrist) takes
# std_msgs/Float64MultiArray on /effort_controller/commands.  The wall renders on one
# joint (joint5) and holds the others' efforts.  Run the wall and the delay node against
# the robot with the remapping (names relative to the nodes, so a namespace works too):
#
#   delay_injection --ros-args --params-file ros2_control_example.yaml \
#       -r joint_states:=/joint_states
#   virtual_wall --ros-args --params-file ros2_control_example.yaml \
#       -r joint_command:=/effort_controller/commands
#
# Without the robot, the mock driver plays it in the same mode (lockstep, so the run is
# exact; it counts answers, as a Float64MultiArray carries no stamp):
#
#   haptic-settle bringup --config ros2_control_example.yaml \
#       --ros-args -r joint_command:=/effort_controller/commands
#
# The wall must answer every state; a real controller applies the newest command each
# cycle, so the loop delay is the robot's own plus delay_ticks (measure it with the
# experiment + analysis; the mock's intrinsic_delay_ticks plays that role here).
/**/joint_driver:
  ros__parameters:
    clock: lockstep
    joint_names: [shoulder, joint5, wrist]   # as joint_state_broadcaster lists them
    active_joint: joint5                      # the simulated joint; the others held still
    command_interface: float64_multi_array    # one effort per joint_names entry
    inertia: 0.19
    damping: 0.0
    stiffness: 0.0
    period: 0.001
    intrinsic_delay_ticks: 2
    initial_position: 0.0
    position_limit: 1.0
    velocity_limit: 10.0
    torque_limit: 200.0
    command_timeout: 0.5
    stats_interval: 1.0
/**/virtual_wall:
  ros__parameters:
    joint_name: joint5                        # picked by name out of /joint_states
    command_interface: float64_multi_array    # for the forward_command_controller
    command_joints: [shoulder, joint5, wrist] # the controller's `joints`, in its order
    hold_efforts: [0.0, 0.0, 0.0]             # Nm for the other joints (joint5's is ignored)
    stiffness: 2000.0
    damping: 20.0
    setpoint: 0.0
    period: 0.001                             # the controller manager's update period
    torque_limit: 60.0
    stiffness_limit: 20000.0
    damping_limit: 40.0
/**/delay_injection:
  ros__parameters:
    delay_ticks: 0
    max_delay_ticks: 6
/**/analysis:
  ros__parameters:
    threshold: 0.02
    joint: joint5
