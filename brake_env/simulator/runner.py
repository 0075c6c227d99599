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

CHUNKS_PER_THREAD = 4
"""Row subsets per thread of :class:`ThreadRunner` (dynamic load balancing)."""


class ThreadRunner:
    """Runs a compiled, GIL-free row kernel over disjoint, interleaved row subsets on a small
    thread pool (the calling thread takes the first subset).  Results do not depend on the
    thread count: rows are independent."""

    def __init__(self, num_threads: int | None = None):
        n = num_threads if num_threads is not None else (os.cpu_count() or 1)
        if int(n) != n or n < 1:
            raise ValueError(f"num_threads must be a positive integer, got {num_threads!r}")
        self.num_threads = int(n)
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
        n_chunks = min(len(rows), CHUNKS_PER_THREAD * n)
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
        return {"num_threads": self.num_threads}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.num_threads = state["num_threads"]
        self._pool = None


__all__ = ["CHUNKS_PER_THREAD", "ThreadRunner"]
