"""A schedule's computations off the caller's thread: :func:`in_worker_thread`.

The experiment node hands it to the runner (:class:`haptic_settle.experiment.runner.Runner`,
``compute``), so the executor goes on taking the recorded messages while the adaptive
schedule identifies the plant or predicts a delay (0.1 to 2.5 s each).  A recorder that
stops taking samples for a second or more makes the loop's reliable DDS writers work on
its backlog, and the real-time loop then misses ticks (``bench/loop.py --recorders
blocked``).
"""

from collections.abc import Callable
from concurrent.futures import Future
import threading


def in_worker_thread(function: Callable[[], object]) -> Future:
    """Run ``function()`` in a new daemon thread; return the future of its result.

    Daemon: a run interrupted meanwhile exits without waiting for the computation.
    """
    future: Future = Future()

    def work():
        if not future.set_running_or_notify_cancel():
            return
        try:
            future.set_result(function())
        except BaseException as error:  # handed to the caller by future.result()
            future.set_exception(error)

    threading.Thread(target=work, name='schedule', daemon=True).start()
    return future
