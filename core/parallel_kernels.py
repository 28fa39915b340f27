"""Numba-parallel kernels launched one at a time, whichever thread launches them.

A kernel compiled with `parallel=True` runs on Numba's threading layer: TBB or OpenMP
where Numba finds them, else its own `workqueue`, which terminates the process when two
Python threads launch parallel kernels at once.  The bake's pool threads do (record
placement traces and sizes its chunks on the pool), so every such kernel is wrapped by
`one_at_a_time`: a launch waits for the one before it.  With TBB or OpenMP that costs an
uncontended lock per call; each launch still spreads over every core.
"""

import functools
import threading

_LAUNCH = threading.Lock()


def one_at_a_time(kernel):
    """Wrap a Numba `parallel=True` dispatcher (called from Python only) so that
    concurrent launches queue."""

    @functools.wraps(kernel)
    def launch(*args):
        with _LAUNCH:
            return kernel(*args)

    return launch
