"""The layers import downward only: parameters -> model -> simulator -> environments, with the
agents (baseline study, regression, commands) above brake_env.  Checked on the source text, so a
lazy import inside a function counts too."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "brake_env"

# module folder -> packages it must not import (the layers above it)
FORBIDDEN = {
    "model": ("brake_env.simulator", "brake_env.envs", "agents", "gymnasium"),
    "simulator": ("brake_env.envs", "agents", "gymnasium"),
    "envs": ("agents",),
    ".": ("agents",),
}


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


@pytest.mark.parametrize("folder", sorted(FORBIDDEN))
def test_modules_import_only_lower_layers(folder):
    files = sorted((PACKAGE / folder).glob("*.py"))
    assert files
    bad = []
    for path in files:
        for name in _imports(path):
            if any(name == f or name.startswith(f + ".") for f in FORBIDDEN[folder]):
                bad.append(f"{path.relative_to(PACKAGE.parent)} imports {name}")
    assert not bad, bad
