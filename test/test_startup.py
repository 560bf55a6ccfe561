"""The experiment's start and the loop's silence against their timeouts (experiment.startup)."""

from haptic_settle.experiment.session import WAIT_NOTICE_S
from haptic_settle.experiment.startup import Startup


def startup():
    now, said = [0.0], []
    return Startup(30.0, 2.0, said.append, clock=lambda: now[0]), now, said


def test_the_run_says_what_it_waits_for_and_gives_up_after_service_timeout():
    start, now, said = startup()
    assert start.missing('subscriber of excitation (the wall)') is None
    now[0] = WAIT_NOTICE_S - 1
    assert start.missing('subscriber of excitation (the wall)') is None
    assert said == ['waiting for subscriber of excitation (the wall) before the first trial']
    now[0] = WAIT_NOTICE_S
    assert start.missing('parameter services of the loop (/virtual_wall)') is None
    assert len(said) == 2 and '/virtual_wall' in said[-1]
    now[0] = 30.5
    assert start.missing('parameter services of the loop (/virtual_wall)') == (
        'the run did not start within service_timeout 30 s: no parameter services of the '
        'loop (/virtual_wall)')


def test_the_loop_is_lost_after_loop_timeout_without_a_state():
    start, now, _ = startup()
    now[0] = 1.9
    assert start.lost() is None
    start.state()
    now[0] = 3.8
    assert start.lost() is None
    now[0] = 4.0
    assert start.lost() == 2.1
