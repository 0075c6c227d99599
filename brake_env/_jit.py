"""The one compilation policy of every hot kernel.

``nogil`` lets batches run on threads; ``cache`` keeps compiled code across processes;
``error_model="numpy"`` makes a division by zero give inf/nan (which the integrator flags as an
unstable state) instead of raising inside compiled code.

Numba checks a cached kernel only against its own source file, not against the files of the
kernels it calls, so an edit (or an upgrade) of one module could leave stale machine code in
the callers.  The compiled code is therefore kept in a folder named by a digest of the whole
package's source (:func:`source_digest`), ``~/.cache/brake_env/numba/<digest>``; any change of
the source starts a fresh folder.  Set ``NUMBA_CACHE_DIR`` to choose the folder yourself.

:class:`DirectCall` calls a kernel's compiled code without numba's per-call type dispatch,
for the single environment's step, where that dispatch was a tenth of the step.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numba import njit

NUMBA_CACHE_ROOT = Path.home() / ".cache" / "brake_env" / "numba"
"""Parent of the digest-named folders of compiled kernels."""


def source_digest() -> str:
    """Digest of every Python source file of the package (names and bytes)."""
    package = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        h.update(path.relative_to(package).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _use_digest_cache_folder() -> None:
    if not os.environ.get("NUMBA_CACHE_DIR"):
        numba.config.CACHE_DIR = str(NUMBA_CACHE_ROOT / source_digest())


_use_digest_cache_folder()

kernel = njit(cache=True, nogil=True, error_model="numpy")
inline_kernel = njit(cache=True, nogil=True, error_model="numpy", inline="always")


class DirectCall:
    """Calls a kernel's compiled code without numba's type dispatch while every argument has
    the type it had at the last dispatched call: arrays the same dtype, dimensions and flags
    (what their numba type is made of), everything else the very same object.  Any other call
    goes through the dispatcher and becomes the new reference.

    A BrakeCrash-v0 step passes a dozen records of arrays; resolving their types costs numba
    about 10 us a call, most of a single environment's Python overhead.  Identity is a safe key
    for the records: they are immutable NamedTuples, kept alive here, so the same objects have
    the same types.  The reference is one tuple, replaced whole, so threads calling at once
    never see half of one."""

    def __init__(self, dispatcher: Any):
        self.dispatcher = dispatcher
        self._reference: tuple[tuple[Any, ...], tuple[Any, ...], Any] | None = None

    @staticmethod
    def _array_key(a: Any) -> tuple[Any, ...] | None:
        if type(a) is not np.ndarray:
            return None
        f = a.flags
        return a.dtype, a.ndim, f.c_contiguous, f.f_contiguous, f.writeable, f.aligned

    def _matches(self, args: tuple[Any, ...], reference: tuple[Any, ...]) -> bool:
        objects, keys, _ = reference
        if len(args) != len(objects):
            return False
        for a, obj, key in zip(args, objects, keys, strict=True):
            if key is None:
                if a is not obj:
                    return False
            elif self._array_key(a) != key:
                return False
        return True

    def __call__(self, *args: Any) -> Any:
        reference = self._reference
        if reference is not None and self._matches(args, reference):
            return reference[2](*args)
        result = self.dispatcher(*args)
        signature = tuple(self.dispatcher.typeof_pyval(a) for a in args)
        overload = self.dispatcher.overloads.get(signature)
        if overload is not None:
            keys = tuple(self._array_key(a) for a in args)
            objects = tuple(None if k is not None else a for a, k in zip(args, keys, strict=True))
            self._reference = (objects, keys, overload.entry_point)
        return result

    def __getstate__(self) -> dict[str, Any]:
        return {"dispatcher": self.dispatcher}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.dispatcher = state["dispatcher"]
        self._reference = None
