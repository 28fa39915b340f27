"""Work on all cores: a thread pool and a scheduler of work items of any kind.

embreex releases the GIL while it traces and numba kernels compiled with `nogil` release
it while they run, so Python threads work in parallel.  A bake's work is cut into
`WorkItem`s (a batch of texel rays, a chunk of receivers for a rasterizer, …), each with
its own random stream and writing only its own results, so the output does not depend on
the order items run in, on timing or on the thread count.  `run_work` runs them largest
first with progress and cancel; estimators reach the pool only through it (and the
tracer's own ray batches).
"""

import os
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable

from .errors import BakeCancelled


def default_thread_count() -> int:
    return max(1, os.cpu_count() or 1)


class WorkPool:
    """A pool of `threads` worker threads (none for one thread: work runs in the caller)."""

    def __init__(self, threads: int = None):
        self.threads = max(1, int(threads or default_thread_count()))
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def submit(self, func, *args) -> Future:
        """func(*args) on the pool, as a Future (without a pool: run here, the Future
        already done).  Only from outside the pool's threads, as map_in_order."""
        if self._pool is not None:
            return self._pool.submit(func, *args)
        future = Future()
        try:
            future.set_result(func(*args))
        except BaseException as error:  # noqa: BLE001 (re-raised by future.result())
            future.set_exception(error)
        return future

    def map_in_order(self, func, items):
        """func over items on the pool; returns the results in item order.  Only for calls
        from outside the pool's threads: a worker submitting again could deadlock."""
        items = list(items)
        if self._pool is None or len(items) <= 1:
            return [func(item) for item in items]
        return list(self._pool.map(func, items))

    def imap_in_order(self, func, items, window: int):
        """Yield (item, func(item)) in item order, keeping up to `window` items in flight:
        unlike map_in_order there is no barrier between groups, a new item starts as soon
        as the oldest one is taken."""
        items = list(items)
        if self._pool is None:
            for item in items:
                yield item, func(item)
            return
        pending = deque()
        feed = iter(items)
        try:
            for item in feed:
                pending.append((item, self._pool.submit(func, item)))
                if len(pending) >= window:
                    break
            while pending:
                item, future = pending.popleft()
                result = future.result()
                for nxt in feed:
                    pending.append((nxt, self._pool.submit(func, nxt)))
                    break
                yield item, result
        finally:
            for _, future in pending:
                future.cancel()
            for _, future in pending:
                if not future.cancelled():
                    future.result()


@dataclass
class WorkItem:
    """One unit of work: `run()` computes a value on a worker thread, `store(value)` puts
    it in place on the caller's thread.  cost: its size in any unit shared by the items
    of one run (rays, receivers × pixels), for ordering and progress."""

    cost: float
    run: Callable
    store: Callable


def run_work(pool: WorkPool, items, should_stop=None, step_cost=2_000_000):
    """Run work items on the pool as one stream, largest first; a generator yielding the
    fraction of the cost done about every `step_cost`, raising BakeCancelled when
    should_stop() turns True (checked before each item starts and after each ends).

    A sliding window of 2 items per thread keeps every thread busy with no barrier:
    items of several passes or objects mix, so no core waits at an object's end.
    Largest first, so that a small item, not a large one, ends the stream on one core.
    """
    items = sorted(items, key=lambda item: -item.cost)
    total = max(1.0, float(sum(item.cost for item in items)))

    def guarded(position):
        if should_stop is not None and should_stop():
            return _STOPPED
        return items[position].run()

    done, next_report = 0.0, step_cost
    for position, value in pool.imap_in_order(guarded, range(len(items)), 2 * pool.threads):
        if value is _STOPPED:
            raise BakeCancelled("bake cancelled")
        items[position].store(value)
        done += items[position].cost
        if done >= next_report or position == len(items) - 1:
            next_report = done + step_cost
            yield done / total
        if should_stop is not None and should_stop():
            raise BakeCancelled("bake cancelled")


_STOPPED = object()
