"""The theory's optima stored on disk (haptic_settle.theory.stored)."""

import json

from haptic_settle.theory import optimum, stored
import pytest


@pytest.fixture
def place(tmp_path, monkeypatch):
    monkeypatch.setenv(stored.ENVIRONMENT, str(tmp_path / 'stored'))
    return tmp_path / 'stored'


def counted():
    """Return a stored function of two numbers and the list of its computations."""
    calls = []

    @stored.stored()
    def ratio(a, b=2.0):
        calls.append((a, b))
        if b == 0:
            raise ZeroDivisionError('b is 0')
        return a / b, a * b
    return ratio, calls


def test_a_result_is_computed_once_and_read_after(place):
    ratio, calls = counted()
    assert ratio(3.0) == ratio(3.0, b=2.0) == ratio(a=3.0) == (1.5, 6.0)
    assert calls == [(3.0, 2.0)]                       # the defaults are part of the key
    assert ratio(0.1, 3.0) == (0.1 / 3.0, 0.1 * 3.0)   # exact floats, through JSON
    assert ratio(0.1, 3.0) == (0.1 / 3.0, 0.1 * 3.0) and len(calls) == 2
    assert len(list(place.glob('*.json'))) == 2 and not list(place.glob('*.tmp'))


def test_a_damaged_entry_is_computed_again_and_rewritten(place):
    ratio, calls = counted()
    ratio(3.0)
    (entry,) = place.glob('*.json')
    for damage in ('', '{"key": "other", "value": [0, 0]}', '[1, 2', '{"value": 1}'):
        entry.write_text(damage)
        assert ratio(3.0) == (1.5, 6.0)
    assert len(calls) == 5
    assert json.loads(entry.read_text())['value'] == [1.5, 6.0]


def test_a_change_of_the_code_is_a_new_entry(place, monkeypatch):
    ratio, calls = counted()
    ratio(3.0)
    monkeypatch.setattr(stored, '_code_digest', lambda: 'another version')
    ratio(3.0)
    ratio(3.0)
    assert len(calls) == 2 and len(list(place.glob('*.json'))) == 2


def test_off_stores_nothing_and_an_error_is_not_stored(place, monkeypatch):
    ratio, calls = counted()
    with pytest.raises(ZeroDivisionError):
        ratio(1.0, 0)
    with pytest.raises(ZeroDivisionError):
        ratio(1.0, 0)
    assert len(calls) == 2 and not place.exists()
    monkeypatch.setenv(stored.ENVIRONMENT, stored.OFF)
    assert stored.directory() is None
    ratio(3.0)
    ratio(3.0)
    assert len(calls) == 4 and not place.exists()


def test_an_unwritable_place_computes_every_time(tmp_path, monkeypatch):
    blocked = tmp_path / 'file'
    blocked.write_text('not a directory')
    monkeypatch.setenv(stored.ENVIRONMENT, str(blocked / 'stored'))
    ratio, calls = counted()
    assert ratio(3.0) == ratio(3.0) == (1.5, 6.0) and len(calls) == 2


def test_the_default_place_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.delenv(stored.ENVIRONMENT, raising=False)
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    assert stored.directory() == tmp_path / 'haptic_settle' / 'theory'
    monkeypatch.delenv('XDG_CACHE_HOME')
    monkeypatch.setenv('HOME', str(tmp_path))
    assert stored.directory() == tmp_path / '.cache' / 'haptic_settle' / 'theory'


def test_the_stored_optima_are_the_computed_ones(place):
    raw = optimum.discrete_optimum.__wrapped__.__wrapped__   # neither cached nor stored
    computed = raw(0.0, threshold=0.05)
    first = optimum.discrete_optimum.__wrapped__(0.0, threshold=0.05)   # computes, stores
    read = optimum.discrete_optimum.__wrapped__(0.0, threshold=0.05)    # reads
    assert computed == first == read and isinstance(read, optimum.DiscreteOptimum)
    alpha, beta, cost = optimum.continuous_optimum.__wrapped__(0.0, threshold=0.05)
    assert (alpha, beta, cost) == optimum.continuous_optimum.__wrapped__(0.0, threshold=0.05)
    assert len(list(place.glob('*.json'))) == 2    # discrete, and its seed: the last one read
