"""Per-record work of learning in forked worker processes, one torch thread each.

Learning's per-record work (perceiving a demonstration, back-propagating its candidate
features to the image) is many small tensor operations: on a 2-core CPU two processes with
one torch thread each do it faster than one process with two threads, and much faster when
the cores are shared with other jobs (threads of one operation wait for each other).
Workers are forked, so they read the parent's records and tracers without copying them;
they send back only results (perceptions, feature locations).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import warnings
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager

import torch

_JOB: tuple | None = None
"""(function, items) of the running ``fork_imap``, inherited by the forked workers."""


def default_workers() -> int:
    """One worker per available core, at most 8."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        n = os.cpu_count() or 1
    return max(1, min(n, 8))


def can_fork() -> bool:
    return "fork" in mp.get_all_start_methods() and not mp.current_process().daemon


@contextmanager
def one_torch_thread():
    """Runs the block with one torch thread (the caller's setting is restored after)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


class Sized:
    """An iterator with a known length (so that progress bars show a total)."""

    def __init__(self, iterator: Iterator, n: int):
        self._it, self._n = iterator, n

    def __iter__(self) -> Iterator:
        return self._it

    def __len__(self) -> int:
        return self._n


def _init_worker() -> None:
    torch.set_num_threads(1)


def _run(i: int):
    fn, items = _JOB
    return i, fn(items[i])


def fork_imap(fn: Callable, items: Sequence, workers: int) -> Iterator[tuple[int, object]]:
    """Yields ``(i, fn(items[i]))`` for every item, in order of completion, computed in up
    to ``workers`` forked processes (in this process, in order, where ``workers`` <= 1,
    there are fewer than 2 items, or fork is not available). Items whose worker died
    (killed, out of memory) are computed in this process instead."""
    global _JOB
    if workers <= 1 or len(items) < 2 or not can_fork():
        for i, x in enumerate(items):
            yield i, fn(x)
        return
    if _JOB is not None:
        raise RuntimeError("fork_imap is not re-entrant")
    _JOB = (fn, items)
    done = set()
    try:
        ctx = mp.get_context("fork")
        with ProcessPoolExecutor(
            min(workers, len(items)), mp_context=ctx, initializer=_init_worker
        ) as pool:
            futures = [pool.submit(_run, i) for i in range(len(items))]
            try:
                for fut in as_completed(futures):
                    i, out = fut.result()
                    done.add(i)
                    yield i, out
            except BrokenProcessPool:
                warnings.warn(
                    "a learning worker died; finishing its records in this process",
                    RuntimeWarning,
                    stacklevel=2,
                )
    finally:
        _JOB = None
    for i, x in enumerate(items):
        if i not in done:
            yield i, fn(x)
