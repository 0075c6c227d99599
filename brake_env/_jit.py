"""The one compilation policy of every hot kernel.

``nogil`` lets batches run on threads; ``cache`` keeps compiled code across processes;
``error_model="numpy"`` makes a division by zero give inf/nan (which the integrator flags as an
unstable state) instead of raising inside compiled code.

Numba checks a cached kernel only against its own source file, not against the files of the
kernels it calls, so an edit (or an upgrade) of one module could leave stale machine code in
the callers.  The compiled code is therefore kept in a folder named by a digest of the whole
package's source (:func:`source_digest`), ``~/.cache/brake_env/numba/<digest>``; any change of
the source starts a fresh folder.  Set ``NUMBA_CACHE_DIR`` to choose the folder yourself.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba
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
