"""Runs a compiled, GIL-free row kernel over the CPU cores (threads over disjoint row subsets).

Every batched computation (trials, studies, vector environments) goes through
:class:`ThreadRunner`; rows are independent, so results do not depend on the thread count.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from brake_env.params import whole_number

CHUNKS_PER_THREAD = 4
"""Default row subsets per thread of :class:`ThreadRunner` (dynamic load balancing)."""


class ThreadRunner:
    """Runs a compiled, GIL-free row kernel over disjoint, interleaved row subsets on a small
    thread pool (the calling thread takes the first subset).  Results do not depend on the
    thread count: rows are independent.

    ``chunks_per_thread`` trades dispatch overhead (about 25 us a call) against load balance:
    a few subsets suit rows of a millisecond (environment steps); whole trials of 25 ms, whose
    cost varies severalfold, balance best one row at a time (``None``)."""

    def __init__(self, num_threads: int | None = None,
                 chunks_per_thread: int | None = CHUNKS_PER_THREAD):
        n = num_threads if num_threads is not None else (os.cpu_count() or 1)
        self.num_threads = whole_number("num_threads", n, 1)
        self.chunks_per_thread = chunks_per_thread
        self._pool: ThreadPoolExecutor | None = None

    def run(self, fn: Callable[..., Any], rows: np.ndarray, *args: Any) -> None:
        n = min(self.num_threads, len(rows))
        if n <= 1:
            if len(rows):
                fn(rows, *args)
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=self.num_threads - 1,
                                            thread_name_prefix="brake_env")
        # More chunks than threads, taken dynamically: rows differ in cost (a crash step costs
        # about ten pre-impact steps), so a static split would leave a core idle.
        n_chunks = len(rows)
        if self.chunks_per_thread is not None:
            n_chunks = min(n_chunks, self.chunks_per_thread * n)
        parts = iter([np.ascontiguousarray(rows[j::n_chunks]) for j in range(n_chunks)])
        lock = threading.Lock()

        def work() -> None:
            while True:
                with lock:
                    part = next(parts, None)
                if part is None:
                    return
                fn(part, *args)

        futures = [self._pool.submit(work) for _ in range(n - 1)]
        work()
        for f in futures:
            f.result()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __getstate__(self) -> dict[str, Any]:
        return {"num_threads": self.num_threads, "chunks_per_thread": self.chunks_per_thread}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.num_threads = state["num_threads"]
        self.chunks_per_thread = state.get("chunks_per_thread", CHUNKS_PER_THREAD)
        self._pool = None


__all__ = ["CHUNKS_PER_THREAD", "ThreadRunner"]
