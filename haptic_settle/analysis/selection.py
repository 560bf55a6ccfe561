"""Which topics and which joint of a bag the analysis reads (docs/CONTRACT.md, Bag layout).

A bag may hold more than one experiment's topics (``ros2 bag record`` of a robot that
also runs a ``joint_state_broadcaster``: ``/joint_states`` next to ``/lwr/joint_states``)
and multi-joint states.  :func:`select` decides, in this order:

- topics: the caller's names (``topics``, or ``namespace`` + the relative names); else
  the one ``trials`` topic of the bag, and for the others the names its ``config``
  record lists (``topics``) when the bag has them, else the topic of that name in the
  ``trials`` topic's namespace, else the only topic of that name.  Several candidates
  and nothing to choose by is refused, with the candidates;
- joint: the caller's, else the ``config`` record's ``joint_name``, else the only joint
  (several are refused by the reader, with the joints).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from haptic_settle.analysis.trials import parse_event
from haptic_settle.bag.reader import BagError, peek, REQUIRED, topic_matches, TOPICS

__all__ = ['Selection', 'select']


@dataclass(frozen=True)
class Selection:
    """The bag topics (relative name -> bag topic) and the joint to analyze."""

    topics: dict[str, str]
    joint: str | None
    """None: the only joint of the states."""


def _candidates(available: dict[str, str], key: str, name: str) -> list[str]:
    """Return the bag's topics of ``key``'s type that ``name`` matches."""
    return sorted(t for t, kind in available.items()
                  if kind == TOPICS[key] and topic_matches(t, name))


def _one(path: Path, key: str, candidates: list[str], how: str) -> str | None:
    """Return the only candidate (None: none); refuse several, naming them."""
    if len(candidates) > 1:
        raise BagError(f'{path}: {len(candidates)} {key} topics ({", ".join(candidates)}) '
                       f'and {how}: choose one (analyze --namespace or --topics)')
    return candidates[0] if candidates else None


def _config(texts: list[str]) -> dict:
    """Return the ``config`` record among a ``trials`` topic's first messages ({} if none)."""
    for text in texts:
        event = parse_event(text)
        if event is not None and event.get('event') == 'config':
            return event
    return {}


def _namespace(topic: str) -> str:
    """Return a topic's namespace: ``'/lwr/trials'`` -> ``'/lwr/'``, ``'/trials'`` -> ``'/'``."""
    return topic[:topic.rfind('/') + 1]


def select(path: str | Path, topics: dict[str, str] | None = None,
           namespace: str | None = None, joint: str | None = None) -> Selection:
    """Choose the bag topics and the joint to analyze (see the module docstring).

    Parameters
    ----------
    path : str or Path
        The bag.
    topics : dict, optional
        Topic names by relative name (``{'joint_states': '/lwr/joint_states'}``; a
        relative name matches the last components of a topic).
    namespace : str, optional
        Read ``<namespace>/joint_states``, ... (``'lwr'`` or ``'/lwr'``); ``topics``
        overrides it per topic.
    joint : str, optional
        The joint to read (default: the ``config`` record's, else the only one).

    Returns
    -------
    Selection
        Exact bag topic names (a topic absent from the bag is left out) and the joint.

    Raises
    ------
    BagError
        The bag cannot be opened, or a topic cannot be told (one line, the candidates).
    """
    path = Path(path)
    available, texts = peek(path)
    given = dict(topics or {})
    if namespace is not None:
        prefix = '/' + '/'.join(p for p in namespace.split('/') if p)
        given = {key: f'{prefix.rstrip("/")}/{key}' for key in TOPICS} | given
    chosen: dict[str, str] = {}
    for key, name in given.items():
        if key not in TOPICS:
            raise ValueError(f'unknown topic {key!r}: topics are {", ".join(TOPICS)}')
        found = _one(path, key, _candidates(available, key, name), f'{name!r} matches each')
        if found is None and key in REQUIRED:
            raise BagError(f'{path}: no {TOPICS[key]} topic {name!r} in the bag (topics: '
                           f'{", ".join(sorted(available)) or "none"})')
        if found is not None:
            chosen[key] = found
    if 'trials' not in chosen:
        trials = _one(path, 'trials', _candidates(available, 'trials', 'trials'),
                      'nothing tells which experiment to analyze')
        if trials is None:
            return Selection(given, joint)   # the reader names what is missing
        chosen['trials'] = trials
    config = _config(texts.get(chosen['trials'], []))
    recorded = config.get('topics') if isinstance(config.get('topics'), dict) else {}
    for key in TOPICS:
        if key in chosen:
            continue
        candidates = _candidates(available, key, key)
        if recorded.get(key) in candidates:
            chosen[key] = recorded[key]
        elif (sibling := _namespace(chosen['trials']) + key) in candidates:
            chosen[key] = sibling
        elif (found := _one(path, key, candidates, f'none is in the namespace of '
                                                   f'{chosen["trials"]}')) is not None:
            chosen[key] = found
    recorded_joint = config.get('joint_name')
    if joint is None and isinstance(recorded_joint, str) and recorded_joint:
        joint = recorded_joint
    return Selection(chosen, joint)
