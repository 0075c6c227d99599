"""Compiled kernels are cached in a folder named by a digest of the whole package source, so an
edit of one module cannot leave stale machine code in the kernels of another that call it."""

from __future__ import annotations

import importlib.util
import os
import shutil
from pathlib import Path

import numba
import pytest

import brake_env._jit as jit


def _digest_of_copy(root: Path) -> str:
    spec = importlib.util.spec_from_file_location("brake_env_copy_jit", root / "_jit.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.source_digest()


@pytest.mark.skipif(bool(os.environ.get("NUMBA_CACHE_DIR")), reason="NUMBA_CACHE_DIR chosen")
def test_cache_folder_is_named_by_the_source_digest():
    assert Path(numba.config.CACHE_DIR) == jit.NUMBA_CACHE_ROOT / jit.source_digest()


def test_any_source_edit_changes_the_digest(tmp_path):
    package = Path(jit.__file__).resolve().parent
    copy = tmp_path / "brake_env"
    shutil.copytree(package, copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert _digest_of_copy(copy) == jit.source_digest()
    target = copy / "simulator" / "integrator.py"
    target.write_text(target.read_text() + "\n# edited\n")
    edited = _digest_of_copy(copy)
    assert edited != jit.source_digest()
    (copy / "envs" / "new_module.py").write_text("X = 1\n")
    assert _digest_of_copy(copy) not in (edited, jit.source_digest())
