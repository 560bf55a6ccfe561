"""The experiment's log lines: progress, finished trials, the adaptive schedule's reports.

Long runs show progress: after every trial the node logs :func:`trial_line` (the
trial, its verdict and :func:`progress_line`: trial N of about M, elapsed, estimated
time left, verdict counts).
"""

from collections.abc import Mapping
import math

from haptic_settle.records.verdict import Verdict


def progress_line(done: int, total: int, elapsed_s: float, counts: Mapping[str, int]) -> str:
    """Return 'trial N of M, elapsed, time left, verdict counts' for the log.

    Parameters
    ----------
    done : int
        Trials finished.
    total : int
        Trials expected in all (an estimate; at least ``done``).
    elapsed_s : float
        Time since the first trial, s.
    counts : mapping
        Trials per verdict.

    Returns
    -------
    str
        E.g. ``trial 10 of ~40, elapsed 0:30, about 1:30 left (8 settled, 2 unstable)``.
    """
    total = max(total, done)
    left = elapsed_s / done * (total - done) if done else math.nan
    counted = ', '.join(f'{counts[v]} {v}' for v in Verdict if counts.get(v))
    left_text = '?' if math.isnan(left) else _clock(left)
    return (f'trial {done} of ~{total}, elapsed {_clock(elapsed_s)}, '
            f'about {left_text} left ({counted or "none yet"})')


def trial_line(record: Mapping, progress: str) -> str:
    """Return the log line of a finished trial (its ``/trials`` record) and the progress."""
    cost = f", C* = {record['Cstar']}" if record['Cstar'] is not None else ''
    reason = f" ({record['reason']})" if record['reason'] else ''
    return (f"trial {record['trial']}: K={record['K']:g} B={record['B']:g} "
            f"d+={record['added_delay_ticks']}: {record['verdict']}{cost}{reason}; "
            + progress)


def adaptive_line(event: Mapping) -> str:
    """Return the log line of an adaptive schedule's report (``{"event": "adaptive"}``)."""
    predicted, measured = event.get('predicted') or {}, event.get('measured') or {}
    return (f"adaptive, added delay {event['added_delay_ticks']}: predicted C* = "
            f"{predicted.get('Cstar')} at K={predicted.get('K', math.nan):.6g} "
            f"B={predicted.get('B', math.nan):.6g}; measured C* = {measured.get('Cstar')} at "
            f"K={measured.get('K', math.nan):.6g} B={measured.get('B', math.nan):.6g}; "
            f"{event['trials']} trials ({event['stopped']})")


def _clock(seconds: float) -> str:
    minutes, seconds = divmod(int(round(seconds)), 60)
    return f'{minutes}:{seconds:02d}'
