"""The controller process (delay injection + wall on one executor) and the robot layout."""

import os
from pathlib import Path
import shutil
import sys
import time

from haptic_settle.cli.bringup import loop_commands, loop_parameters, write_params_file
from haptic_settle.loop.realtime import CPU_DMA_LATENCY, RECEIVERS
from haptic_settle.theory.response import discrete_step_response
import pytest
from ros_harness import executable_path
from test_loop_nodes import (
    excite,
    INERTIA,
    PERIOD,
    Recorder,
    replay_loop,
    TAU0,
    wait_recording,
)

CONTROLLER_NODES = ('controller', 'delay_injection', 'virtual_wall')


def start_robot(graph, tmp_path, **overrides):
    """Start ``joint_driver`` and ``controller`` (the robot layout) from config/mock.yaml."""
    params_file = write_params_file(loop_parameters('mock', overrides), tmp_path / 'loop.yaml')
    driver = graph.start('joint_driver', params_file=params_file)
    controller = graph.start('controller', params_file=params_file, node='controller')
    for name in CONTROLLER_NODES:
        graph.wait_for_spinning(name)
    return driver, controller


@pytest.mark.ros
@pytest.mark.timeout(90)
@pytest.mark.parametrize('stiffness, damping, intrinsic, added', [
    (2000.0, 20.0, 2, 0),    # d = 2: the LWR's own delay
    (1000.0, 12.0, 2, 3),    # d = 5: intrinsic 2 + injected 3
])
def test_lockstep_response_is_the_separate_nodes_bit_for_bit(ros_graph, tmp_path, stiffness,
                                                             damping, intrinsic, added):
    states = Recorder(ros_graph, 'joint_states')
    commands = Recorder(ros_graph, 'joint_command')
    driver, controller = start_robot(
        ros_graph, tmp_path, joint_driver={'intrinsic_delay_ticks': intrinsic},
        delay_injection={'delay_ticks': added},
        virtual_wall={'stiffness': stiffness, 'damping': damping})
    wait_recording(ros_graph, states, commands)
    excite(ros_graph)
    d, n = intrinsic + added, 400
    ros_graph.spin_until(lambda: commands.first_nonzero_effort is not None, 20, 'the onset')
    n0 = commands.first_nonzero_effort + d
    ros_graph.spin_until(lambda: states.last >= n0 + n, 25, 'the step response')
    measured = [states.by_tick[k].position[0] for k in range(n0, n0 + n)]
    # replay_loop is the loop's pure modules, equal bit for bit to the three separate node
    # processes (test_loop_nodes.test_lockstep_response_equals_theory).
    assert measured == replay_loop(stiffness, damping, intrinsic, added,
                                   commands.first_nonzero_effort, n0 + n)[n0:]
    expected = discrete_step_response(stiffness * PERIOD ** 2 / INERTIA,
                                      damping * PERIOD / INERTIA, d, n)
    assert abs(measured[-1] - expected[-1] * TAU0 * PERIOD ** 2 / INERTIA) < 1e-9
    assert ros_graph.stop(controller) == 0 and ros_graph.stop(driver) == 0
    assert 'Traceback' not in controller.output()
    assert 'garbage collections while idle' in controller.output()  # logged at shutdown


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_the_wall_takes_its_states_from_the_delay_node_in_process(ros_graph, tmp_path):
    """In the controller a state reaches the wall in the delay node's callback, not by topic.

    The wall has no ``delayed_joint_states`` subscription, the topic is still published for
    the recording, and every delayed state is answered by its command.
    """
    delayed = Recorder(ros_graph, 'delayed_joint_states')
    commands = Recorder(ros_graph, 'joint_command')
    driver, controller = start_robot(ros_graph, tmp_path,
                                     delay_injection={'delay_ticks': 3},
                                     virtual_wall={'stiffness': 1000.0, 'damping': 12.0})
    wait_recording(ros_graph, delayed, commands)
    # The wall's endpoints are discovered (its excitation reader) before its absence counts.
    ros_graph.spin_until(lambda: 'virtual_wall' in [
        r.node_name for r in ros_graph.probe.get_subscriptions_info_by_topic('/excitation')],
        20, "the wall's excitation subscription")
    readers = ros_graph.probe.get_subscriptions_info_by_topic('/delayed_joint_states')
    assert 'virtual_wall' not in [r.node_name for r in readers], readers
    excite(ros_graph)
    ros_graph.spin_until(lambda: commands.first_nonzero_effort is not None, 20, 'the onset')
    ros_graph.spin_until(lambda: delayed.last >= commands.first_nonzero_effort + 50, 20,
                         'the response')
    answered = range(commands.first_nonzero_effort, commands.first_nonzero_effort + 50)
    assert all(k in delayed.by_tick and k in commands.by_tick for k in answered)
    assert ros_graph.stop(controller) == 0 and ros_graph.stop(driver) == 0


def _refusals(output):
    return [line for line in output.splitlines() if 'refused' in line]


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_refused_hygiene_is_one_line_each_and_the_node_runs(ros_graph, tmp_path):
    # As root (this sandbox) SCHED_FIFO is granted; without CAP_SYS_NICE it is refused as
    # for a normal user: drop the capability for the controller when running as root.
    prefix = []
    if os.geteuid() == 0:
        setpriv = shutil.which('setpriv')
        assert setpriv, 'setpriv (util-linux) is needed to drop CAP_SYS_NICE as root'
        prefix = [setpriv, '--inh-caps=-sys_nice', '--bounding-set=-sys_nice']
    argv = [*prefix, executable_path('controller')]  # setpriv execs the controller
    controller = ros_graph.start(argv[0], *argv[1:], node='controller',
                                 params={'realtime_priority': 50, 'cpu_affinity': [4096]})
    for name in CONTROLLER_NODES:
        ros_graph.wait_for_spinning(name)
    assert ros_graph.get_parameters('virtual_wall', ['stiffness']) == {'stiffness': 0.0}
    assert ros_graph.stop(controller) == 0
    refusals = _refusals(controller.output())
    assert len(refusals) == 2, controller.output()
    assert any('cpu_affinity [4096] refused by the OS' in line for line in refusals)
    assert any('realtime_priority 50 refused by the OS' in line and 'CAP_SYS_NICE' in line
               for line in refusals)
    assert 'Traceback' not in controller.output()


@pytest.mark.ros
@pytest.mark.timeout(60)
@pytest.mark.serial
@pytest.mark.skipif(os.geteuid() != 0, reason='SCHED_FIFO granted only with privileges')
def test_granted_priority_runs_the_loop_threads_fifo_and_pins_every_thread(ros_graph):
    """SCHED_FIFO for the executor, its timer and the DDS receive threads, all pinned.

    A DDS thread that is not on the loop's path (events, the asynchronous writer, ones
    started later) stays under SCHED_OTHER: at the loop's priority it could take the core.
    The wake-up latency limit is held.
    """
    core = max(os.sched_getaffinity(0))
    controller = ros_graph.start('controller', params={'realtime_priority': 10,
                                                       'cpu_affinity': [core],
                                                       'cpu_dma_latency': 0},
                                 node='controller')
    ros_graph.wait_for_spinning('virtual_wall')
    deadline = time.monotonic() + 10.0   # the executor's threads: once it spins
    while 'threads the executor started' not in controller.output():
        assert time.monotonic() < deadline, controller.output()
        time.sleep(0.05)
    pid = controller.popen.pid
    # The wake-up latency limit is held as long as the device stays open.
    assert CPU_DMA_LATENCY in [os.path.realpath(f'/proc/{pid}/fd/{fd}')
                               for fd in os.listdir(f'/proc/{pid}/fd')]
    threads = {int(t): Path(f'/proc/{pid}/task/{t}/comm').read_text().strip()
               for t in os.listdir(f'/proc/{pid}/task')}
    fifo = {t for t in threads  # the policy carries the SCHED_RESET_ON_FORK flag
            if os.sched_getscheduler(t) & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO}
    receivers = {t for t, name in threads.items()
                 if name.startswith(RECEIVERS) and name.rsplit('.', 1)[-1].isdigit()}
    assert receivers and pid not in receivers
    timers = fifo - {pid} - receivers       # the EventsExecutor's timer thread
    assert len(timers) == 1 and threads[min(timers)] == threads[pid], threads
    assert fifo == {pid} | receivers | timers, threads
    assert len(threads) > len(fifo)  # the DDS events thread, at least
    assert all(os.sched_getaffinity(t) == {core} for t in threads)
    assert ros_graph.stop(controller) == 0
    assert not _refusals(controller.output())
    assert 'realtime_priority: SCHED_FIFO 10 (the executor thread and ' in controller.output()
    assert (f'realtime_priority: SCHED_FIFO 10 for the threads the executor started '
            f'({threads[pid]} {min(timers)}: its timers)' in controller.output())
    assert 'cpu_dma_latency: 0 us on every CPU while this process runs' in controller.output()


def test_robot_layout_is_driver_and_controller():
    (driver, driver_argv), (controller, argv) = loop_commands('/p.yaml', 'robot', 'single')
    assert (driver, controller) == ('joint_driver', 'controller')
    assert driver_argv[1:3] == ['-m', 'haptic_settle.nodes.joint_driver']
    assert argv[:3] == [sys.executable, '-m', 'haptic_settle.nodes.controller']
    assert argv[-3:] == ['--ros-args', '--params-file', '/p.yaml'] and 'single' in argv
    parameters = loop_parameters('mock', {'controller': {'cpu_affinity': [1]}})
    assert parameters['controller'] == {'cpu_affinity': [1]}
    assert 'controller' not in loop_parameters('mock')  # only when asked for


@pytest.mark.ros
@pytest.mark.timeout(60)
def test_bringup_robot_layout_stops_every_node_on_ctrl_c(ros_graph):
    bringup = ros_graph.start('haptic-settle', 'bringup', '--config', 'mock', '--layout',
                              'robot', '--set', 'virtual_wall.stiffness=800.0',
                              '--set', 'controller.gc_idle_interval=0.5', node='joint_driver')
    for name in ('joint_driver', *CONTROLLER_NODES):
        ros_graph.wait_for_spinning(name)
    assert ros_graph.get_parameters('virtual_wall', ['stiffness']) == {'stiffness': 800.0}
    assert ros_graph.get_parameters('controller', ['gc_idle_interval']) == {
        'gc_idle_interval': 0.5}
    assert ros_graph.stop(bringup) == 0
    assert 'Traceback' not in bringup.output()
