"""Damaged bags, generated from a seed: ``haptic-settle analyze`` never goes silently wrong.

Every damaged copy of one experiment bag (written by :class:`BagWriter`, so with CRCs)
must end as the clean answer of the undamaged bag, as a result that lists problems, or
as one error line with a non-zero exit; never a traceback, never longer than
``CASE_SECONDS``, never a clean result that differs from the undamaged one, never a
change to the input.
"""

import contextlib
import hashlib
import io
import json
import math
from pathlib import Path
import random
import shutil
import signal
import struct
import time

from haptic_settle.bag.mcap import check_integrity
from haptic_settle.bag.recovery import readable_messages
from haptic_settle.bag.writer import BagWriter, JOINT_STATE, STRING, TYPESTORE
from haptic_settle.cli.main import main
import numpy as np
import pytest
from synthetic_bags import MockPlant, Protocol, write_bag

pytestmark = pytest.mark.slow  # seconds to minutes each: left out of make test-fast

SEED = 15
#: Longest an analysis of one damaged bag may take (s): longer is a hang.
CASE_SECONDS = 120
PROTOCOL = Protocol(mode='grid', stiffnesses=(2000.0, 3000.0, 4000.0), dampings=(20.0, 30.0),
                    max_ticks=500)


class Hang(BaseException):
    """The analysis of one bag took longer than CASE_SECONDS."""


def transform_bag(source: Path, target: Path, change=None) -> None:
    """Copy ``source`` into a BagWriter bag, checkpointing after each trial event.

    ``change(topic, log_ns, data)`` returns the list of ``(topic, log_ns, data)`` to write
    instead of that message.
    """
    with BagWriter(target) as bag:
        for topic, log_ns, data in readable_messages(source):
            for item in (change(topic, log_ns, bytes(data)) if change else
                         [(topic, log_ns, data)]):
                bag.write(*item)
                if item[0] == '/trials':
                    bag.checkpoint()


def trial_events(change_event):
    """Return a change that rewrites the JSON of the trial events with ``change_event``."""
    def change(topic, log_ns, data):
        if topic != '/trials':
            return [(topic, log_ns, data)]
        event = json.loads(TYPESTORE.deserialize_cdr(data, STRING).data)
        texts = change_event(event) if 'event' not in event else [json.dumps(event)]
        string = TYPESTORE.types[STRING]
        return [(topic, log_ns, bytes(TYPESTORE.serialize_cdr(string(data=t), STRING)))
                for t in texts]
    return change


def hostile(field, value, trial=1):
    """Set ``field`` of trial ``trial``'s event to ``value`` (``...``: delete it)."""
    def change_event(event):
        if event.get('trial') == trial:
            if value is ...:
                event.pop(field, None)
            else:
                event[field] = value
        return [json.dumps(event)]
    return trial_events(change_event)


def duplicated(event):
    return [json.dumps(event)] * 2


def garbage(event):
    return ['{"trial": ' if event.get('trial') == 2 else json.dumps(event)]


def infinite_positions(topic, log_ns, data):
    if topic == '/joint_states' and 300_000_000 < log_ns < 310_000_000:  # in trial 1
        msg = TYPESTORE.deserialize_cdr(data, JOINT_STATE)
        msg.position = np.array([math.inf])
        data = bytes(TYPESTORE.serialize_cdr(msg, JOINT_STATE))
    return [(topic, log_ns, data)]


def records(data: bytes):
    """(offset, opcode, length) of the data records of an MCAP file."""
    position = 8
    while position + 9 <= len(data):
        opcode, length = struct.unpack_from('<BQ', data, position)
        yield position, opcode, length
        if opcode == 0x0F:
            return
        position += 9 + length


def byte_cases(data: bytes, rng: random.Random):
    """(name, damaged bytes) of the MCAP file: cuts and flipped bytes."""
    chunks = [(o, n) for o, op, n in records(data) if op == 0x06]
    others = [(o, n) for o, op, n in records(data) if op not in (0x06, 0x0F)]
    summary_start = struct.unpack_from('<Q', data, len(data) - 37 + 9)[0]
    cases = []
    for _ in range(8):
        cut = rng.randrange(9, len(data))
        cases.append((f'cut at {cut}', data[:cut]))
    for _ in range(10):
        offset, length = rng.choice(chunks)
        cases.append(('chunk flip', flip(data, offset + 9 + 40 + rng.randrange(length - 40),
                                         rng)))
    for _ in range(6):
        offset, length = rng.choice(others)
        cases.append(('record flip', flip(data, offset + rng.randrange(9 + length), rng)))
    for _ in range(6):
        cases.append(('summary flip', flip(data, rng.randrange(summary_start, len(data)), rng)))
    return cases


def flip(data: bytes, offset: int, rng: random.Random) -> bytes:
    damaged = bytearray(data)
    damaged[offset] ^= 1 << rng.randrange(8)
    return bytes(damaged)


def digest(path: Path) -> str:
    sha = hashlib.sha256()
    for file in sorted(path.rglob('*')):
        if file.is_file():
            sha.update(file.name.encode() + file.read_bytes())
    return sha.hexdigest()


def analyze(bag: Path) -> tuple[int, str, str, float]:
    """Run ``haptic-settle analyze BAG --json`` in this process, bounded in time."""
    out, err = io.StringIO(), io.StringIO()

    def expired(signum, frame):
        raise Hang(bag)

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(CASE_SECONDS)
    start = time.monotonic()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(['analyze', str(bag), '--json'])
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    return code, out.getvalue(), err.getvalue(), time.monotonic() - start


@pytest.fixture(scope='module')
def base(tmp_path_factory):
    """Write the undamaged bag (BagWriter, one chunk per trial); return it, its analysis."""
    root = tmp_path_factory.mktemp('fuzz')
    write_bag(root / 'synthetic', MockPlant(), PROTOCOL)
    transform_bag(root / 'synthetic', root / 'base')
    code, out, err, _ = analyze(root / 'base')
    assert code == 0, err
    results = json.loads(out)
    assert results['problems'] == [] and results['trials_analyzed'] == 6
    return root, results


def judge(bag: Path, clean: dict) -> tuple[str, float]:
    """Analyze a damaged bag and check the outcome; return it and the time taken."""
    before = digest(bag)
    code, out, err, seconds = analyze(bag)
    assert 'Traceback' not in err, err
    assert digest(bag) == before, f'{bag} was modified'
    if code:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and 'error' in lines[0], err
        return 'error', seconds
    results = json.loads(out)
    if results['problems']:
        return 'problems', seconds
    assert results['trials'] == clean['trials'] and results['plant'] == clean['plant'], \
        f'{bag}: a clean answer that differs from the undamaged bag'
    return 'clean', seconds


def test_crcs_are_written_and_match(base):
    root, _ = base
    mcap = root / 'base' / 'base.mcap'
    data = mcap.read_bytes()
    with mcap.open('rb') as bio:
        integrity = check_integrity(bio, len(data))
    assert integrity.data_crc is True and integrity.summary_crc is True
    assert not integrity.bad_chunks and integrity.broken_at is None
    chunks = [o for o, op, _ in records(data) if op == 0x06]
    assert len(chunks) >= 6
    assert all(struct.unpack_from('<I', data, o + 9 + 24)[0] for o in chunks)


def test_damaged_bags_never_go_silently_wrong(base):
    root, clean = base
    rng = random.Random(SEED)
    data = (root / 'base' / 'base.mcap').read_bytes()
    outcomes: dict[str, list[str]] = {}
    slowest = 0.0
    for number, (name, damaged) in enumerate(byte_cases(data, rng)):
        bag = root / f'bytes{number}'
        shutil.copytree(root / 'base', bag)
        (bag / 'base.mcap').write_bytes(damaged)
        outcome, seconds = judge(bag, clean)
        slowest = max(slowest, seconds)
        outcomes.setdefault(name.split(' at ')[0], []).append(outcome)
    assert 'clean' not in outcomes['chunk flip'], 'a flipped chunk byte went unnoticed'
    print(f'fuzz outcomes {outcomes}, slowest {slowest:.1f} s')


@pytest.mark.parametrize('name, change, left_out', [
    ('nan setpoint', hostile('setpoint', math.nan), 1),
    ('nan added delay', hostile('added_delay_ticks', math.nan), 1),
    ('end 1e6 s later', hostile('end_ns', 10**15), 1),
    ('K missing', hostile('K', ...), 1),
    ('K nan', hostile('K', math.nan), 1),
    ('K zero', hostile('K', 0.0), 1),
    ('added delay 1e9', hostile('added_delay_ticks', 10**9), 1),
    ('duplicated trials', trial_events(duplicated), 6),
    ('inf positions', infinite_positions, 1),
    ('bad JSON', trial_events(garbage), 0),
])
def test_hostile_trial_events_are_listed_and_left_out(base, name, change, left_out):
    root, clean = base
    bag = root / name.replace(' ', '_')
    transform_bag(root / 'synthetic', bag, change)
    outcome, _ = judge(bag, clean)
    assert outcome == 'problems'
    code, out, _, _ = analyze(bag)
    results = json.loads(out)
    assert len(results['trials_left_out']) == left_out
    assert results['trials_analyzed'] == 6 - (left_out if name != 'duplicated trials' else 0) \
        - (name == 'bad JSON')
    assert all(t['K'] > 0 and 0 <= t['added_delay_ticks'] for t in results['trials'])
