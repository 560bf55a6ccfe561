"""The step-excitation experiment of the paper's Sect. VI, free of rclpy.

- :mod:`.schedules`: what to test next: the paper's protocol (a staircase in ``K``), a
  grid; resuming after the last trial of a bag.
- :mod:`.adaptive`: the theory-guided schedule (probe, estimate, predict, search).
- :mod:`.runner`: the trial state machine
  (:class:`~haptic_settle.experiment.runner.Runner`, its phases and settings),
  which turns the loop's messages into actions.
- :mod:`.worker`: the schedule's computations in a worker thread, so the node goes on
  taking the loop's messages meanwhile.
- :mod:`.actions`: what the runner asks of the node (set parameters, excite, a finished
  trial, a report).
- :mod:`.calls`: the parameter changes to each loop node, one at a time, sent again while
  unanswered.
- :mod:`.parking`: well-damped gains that bring the joint to rest before each step.
- :mod:`.progress`: the log lines (progress, finished trials, reports).
- :mod:`.parameters`: the experiment node's parameters, and the schedule, settings and
  parking gains made from them.
- :mod:`.resume`: continuing a bag after its last finished trial.
- :mod:`.restore`: the loop values found at start, kept next to the bag and put back on
  every way out.
- :mod:`.watch`: which changes of the loop's trial parameters the experiment did not make
  (another participant's: the attempt is run again).
"""
