"""The base install (``pip install -e .``, the README's main command) provides every package
that brake_env and agents import; optional ones are imported only where they are used."""

from __future__ import annotations

import ast
import importlib.metadata
import re
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("brake_env", "agents")
OPTIONAL = {
    "dask": "dask",
    "distributed": "dask",
}
"""Modules of an optional extra (module -> extra): only ``brake-env study --scheduler`` needs
them, and it names the extra to install when they are missing."""


def _normalised(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _core_dependencies() -> set[str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    return {_normalised(re.split(r"[\s\[<>=!~;]", spec, maxsplit=1)[0])
            for spec in project["dependencies"]}


def _third_party_imports() -> dict[str, list[tuple[str, bool]]]:
    """module -> [(file, imported at module level)] for every non-stdlib, non-project import."""
    found: dict[str, list[tuple[str, bool]]] = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            top = {id(node) for node in tree.body}
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    names = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    module = name.split(".")[0]
                    if module in sys.stdlib_module_names or module in PACKAGES:
                        continue
                    found.setdefault(module, []).append(
                        (str(path.relative_to(ROOT)), id(node) in top))
    return found


def test_every_import_is_a_core_dependency_or_a_lazy_optional_one():
    core = _core_dependencies()
    distributions = importlib.metadata.packages_distributions()
    imports = _third_party_imports()
    assert "cma" in imports and "numba" in imports  # the scan sees the code
    missing = {}
    for module, places in imports.items():
        if module in OPTIONAL:
            eager = [f for f, at_top in places if at_top]
            assert not eager, f"optional {module} imported at module level in {eager}"
            continue
        provided = {_normalised(d) for d in distributions.get(module, [module])}
        if not provided & core:
            missing[module] = sorted({f for f, _ in places})
    assert not missing, ("imported but not in pyproject's [project] dependencies: "
                         f"{missing}")
