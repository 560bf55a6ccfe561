"""The theory's optima stored on disk, shared by every process of the user.

An optimum of the rigid loop (:mod:`.optimum`: Table II, the stars of Fig. 10, the slope
``C0`` of eq. (6)) is a pure function of its arguments and takes 0.1 to 0.6 s; every
analysis, every figure and every command computes the same ones again in a new process.
:func:`stored` keeps each result in a small JSON file named by a digest of

- the function's qualified name and its arguments (defaults applied, floats exact);
- the source of this package's ``theory`` modules and the numpy and scipy versions, so a
  change of the code or of the numerics is a new entry, never a stale one.

The files are in ``$HAPTIC_SETTLE_CACHE`` if set (``off``: nothing is stored), else
``$XDG_CACHE_HOME/haptic_settle/theory``, else ``~/.cache/haptic_settle/theory``.  A file
is written whole or not at all (a temporary file renamed); one that is missing, unreadable
or not what was stored is computed again and rewritten.  ``bench/`` scripts that time the
theory set ``HAPTIC_SETTLE_CACHE=off``.

Examples
--------
>>> from haptic_settle.theory.optimum import continuous_optimum
>>> alpha, beta, cost = continuous_optimum(2.0)   # computed once, then read
"""

from collections.abc import Callable
import contextlib
import functools
import hashlib
from importlib.metadata import version
import inspect
import json
import os
from pathlib import Path
import tempfile

ENVIRONMENT = 'HAPTIC_SETTLE_CACHE'
"""The variable naming the directory (``off``: no storing)."""
OFF = 'off'


def directory() -> Path | None:
    """Return the directory of the stored results (None: storing is off)."""
    chosen = os.environ.get(ENVIRONMENT)
    if chosen == OFF:
        return None
    if chosen:
        return Path(chosen)
    base = os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache'
    return Path(base) / 'haptic_settle' / 'theory'


@functools.cache
def _code_digest() -> str:
    """Return a digest of the theory's source and the numerics' versions."""
    digest = hashlib.sha256(f'numpy {version("numpy")} scipy {version("scipy")}'.encode())
    for path in sorted(Path(__file__).parent.glob('*.py')):
        digest.update(path.name.encode() + b'\0' + path.read_bytes())
    return digest.hexdigest()


def stored(encode: Callable = list, decode: Callable = tuple):
    """Decorate a pure function of JSON-able arguments: its results are stored on disk.

    Parameters
    ----------
    encode : callable
        Turns a result into a JSON-able value (default: a tuple into a list).
    decode : callable
        Turns that value back into the result (default: a list into a tuple).

    Returns
    -------
    callable
        The decorator.  An exception of the function is raised and nothing is stored.
    """
    def decorate(function):
        signature = inspect.signature(function)

        @functools.wraps(function)
        def wrapper(*args, **kwargs):
            place = directory()
            if place is None:
                return function(*args, **kwargs)
            bound = signature.bind(*args, **kwargs)
            bound.apply_defaults()
            key = json.dumps([function.__qualname__, bound.arguments, _code_digest()],
                             sort_keys=True, default=list)
            path = place / f'{hashlib.sha256(key.encode()).hexdigest()}.json'
            try:
                entry = json.loads(path.read_text())
                if entry['key'] == key:
                    return decode(entry['value'])
            except (OSError, ValueError, KeyError, TypeError):
                pass
            result = function(*args, **kwargs)
            _write(path, {'key': key, 'value': encode(result)})
            return result
        return wrapper
    return decorate


def _write(path: Path, entry: dict) -> None:
    """Write ``entry`` to ``path`` whole or not at all; a failure leaves nothing stored."""
    written = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile('w', dir=path.parent, suffix='.tmp',
                                         delete=False) as file:
            written = file.name
            json.dump(entry, file)
        os.replace(written, path)
    except OSError:
        if written is not None:
            with contextlib.suppress(OSError):
                os.unlink(written)
