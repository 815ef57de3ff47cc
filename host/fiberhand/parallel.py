"""Long jobs over worker processes with one progress count, and a progress printer.

Workers report units done (frames) with `advance`; the parent polls the
shared count and calls ``progress(done, total)`` about twice a second. With
one worker everything runs in this process and `advance` reports directly.
Processes fork (Linux), so task functions and arguments need not be
importable by name, only picklable results.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TextIO, TypeVar

T = TypeVar("T")
ProgressFn = Callable[[int, int], None]

_shared: Any = None  # multiprocessing.Value in a worker
_local: list[Any] = []  # [done, total, progress] when running in this process


def _init_worker(counter: Any) -> None:
    global _shared
    _shared = counter


def advance(units: int) -> None:
    """Report ``units`` more done (call from inside a task)."""
    if _shared is not None:
        with _shared.get_lock():
            _shared.value += units
    elif _local:
        _local[0] += units
        if _local[2] is not None:
            _local[2](_local[0], _local[1])


def advancer(weight: int = 1) -> Callable[[int], None]:
    """A stage's ``progress(done_so_far)`` callback turned into `advance` calls of
    ``weight`` units per item."""
    done = [0]

    def tick(k: int) -> None:
        advance(weight * (k - done[0]))
        done[0] = k

    return tick


#: Loops report their progress every this many items (and at the end).
REPORT_EVERY = 30


def report(progress: Callable[[int], None] | None, done: int, total: int) -> None:
    """Call ``progress(done)`` every `REPORT_EVERY` items and at ``total``."""
    if progress is not None and (done % REPORT_EVERY == 0 or done == total):
        progress(done)


def default_workers(n_tasks: int) -> int:
    return max(1, min(os.cpu_count() or 1, n_tasks))


def run_tasks(fn: Callable[..., T], tasks: Sequence[tuple[Any, ...]], *, total: int,
              workers: int | None = None, progress: ProgressFn | None = None) -> list[T]:
    """``[fn(*args) for args in tasks]`` over ``workers`` processes, results in task order.

    ``total``: the units the tasks will `advance` in all (for the progress
    callback). An exception in a task is raised here.
    """
    n = default_workers(len(tasks)) if workers is None else max(1, min(workers, len(tasks)))
    if n == 1:
        _local[:] = [0, total, progress]
        try:
            return [fn(*args) for args in tasks]
        finally:
            _local.clear()
    context = multiprocessing.get_context("fork")
    counter = context.Value("q", 0)
    with ProcessPoolExecutor(n, mp_context=context, initializer=_init_worker,
                             initargs=(counter,)) as pool:
        futures = [pool.submit(fn, *args) for args in tasks]
        while not all(f.done() for f in futures):
            time.sleep(0.5)
            if progress is not None:
                progress(int(counter.value), total)
        results = [f.result() for f in futures]
    if progress is not None:
        progress(total, total)
    return results


class ProgressPrinter:
    """``progress(done, total)`` as one line per stage: redrawn on a terminal, else every 10 %."""

    def __init__(self, label: str, stream: TextIO | None = None) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.started = time.perf_counter()
        self._last_decile = -1
        self._closed = False

    def __call__(self, done: int, total: int) -> None:
        if self._closed:
            return
        fraction = min(done / total, 1.0) if total > 0 else 1.0
        elapsed = time.perf_counter() - self.started
        eta = elapsed * (1.0 - fraction) / fraction if fraction > 0 else float("nan")
        text = (f"{self.label}: {done}/{total} ({100 * fraction:3.0f} %), {elapsed:.0f} s"
                + (f", about {eta:.0f} s left" if 0 < fraction < 1 else ""))
        if self.stream.isatty():
            self.stream.write("\r" + text.ljust(78))
            if fraction >= 1.0:
                self.stream.write("\n")
                self._closed = True
        else:
            decile = int(fraction * 10)
            if decile > self._last_decile:
                self._last_decile = decile
                self.stream.write(text + "\n")
            if fraction >= 1.0:
                self._closed = True
        self.stream.flush()
