"""Tests of haptic_settle.loop.delay_line: exact tick-counted delay, pre-fill, resizing."""

from haptic_settle.loop.delay_line import DelayLine
from hypothesis import given
from hypothesis import strategies as st
import pytest


def run(line, items):
    return [line.push(item) for item in items]


@pytest.mark.parametrize('delay', [0, 1, 2, 5])
def test_output_is_input_delay_ticks_earlier_after_prefill(delay):
    out = run(DelayLine(delay, 8), range(40))
    assert out[:delay] == [0] * delay  # pre-filled with the first item
    assert out[delay:] == list(range(40 - delay))
    assert all(j - out[j] == delay for j in range(delay, 40))


def test_shrinking_skips_and_is_exact_at_once():
    line = DelayLine(4, 8)
    run(line, range(10))
    line.resize(1)
    assert run(line, range(10, 15)) == [9, 10, 11, 12, 13]


def test_growing_holds_last_output_then_is_exact():
    line = DelayLine(2, 8)
    assert run(line, range(6))[-1] == 3
    line.resize(4)
    # state 3 is held until the input is 4 ahead of the next one, then exactly 4 behind
    assert run(line, range(6, 12)) == [3, 3, 4, 5, 6, 7]


@given(st.lists(st.integers(0, 6), min_size=1, max_size=8), st.integers(0, 6))
def test_never_reorders_and_settles_on_the_delay(delays, start):
    line = DelayLine(start, 6)
    out = []
    item = 0
    for delay in delays:
        line.resize(delay)
        for _ in range(10):
            out.append(line.push(item))
            item += 1
        assert item - 1 - out[-1] == delay  # after 10 ticks (> max) exactly delay behind
    assert out == sorted(out)


@pytest.mark.parametrize('delay, maximum', [(-1, 3), (4, 3), (1.5, 3), (True, 3), (1, -1)])
def test_refuses_bad_delays(delay, maximum):
    with pytest.raises(ValueError):
        DelayLine(delay, maximum)


def test_refused_resize_keeps_old_delay():
    line = DelayLine(2, 3)
    with pytest.raises(ValueError, match='exceeds max_delay_ticks'):
        line.resize(4)
    assert line.delay_ticks == 2
    assert run(line, range(5)) == [0, 0, 0, 1, 2]
