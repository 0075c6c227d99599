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


LOCK = ROOT / "requirements.lock"


def _locked_versions() -> dict[str, str]:
    pins = {}
    for line in LOCK.read_text(encoding="utf-8").splitlines():
        if line and not line.startswith((" ", "#")):
            name, _, version = line.partition("==")
            assert version, f"requirements.lock: {line!r} is not pinned with =="
            pins[_normalised(name)] = version.strip()
    return pins


def test_the_lock_file_pins_every_dependency_within_pyprojects_ranges():
    """requirements.lock (what CI installs, so that a result can be reproduced on the same
    software stack later) pins every core and test dependency of pyproject.toml at a version
    that pyproject allows: a range changed without locking again fails here."""
    from packaging.requirements import Requirement

    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    pins = _locked_versions()
    assert len(pins) > 50 and "torch" in pins
    outside = {}
    for spec in [*project["dependencies"], *project["optional-dependencies"]["test"]]:
        requirement = Requirement(spec)
        version = pins.get(_normalised(requirement.name))
        if version is None or not requirement.specifier.contains(version, prereleases=True):
            outside[str(requirement)] = version
    assert not outside, f"not locked within pyproject's range (locked version): {outside}"


def test_the_installed_stack_is_the_locked_one_when_installed_from_the_lock():
    """In an environment installed from requirements.lock (CI's), every locked distribution is
    installed at exactly its locked version."""
    pins = _locked_versions()
    installed = {_normalised(d.metadata["Name"]): d.version
                 for d in importlib.metadata.distributions()}
    if installed.get("torch") != pins["torch"] or installed.get("numpy") != pins["numpy"]:
        import pytest

        pytest.skip("not installed from requirements.lock")
    differing = {name: (version, installed.get(name)) for name, version in pins.items()
                 if installed.get(name) != version}
    assert not differing, f"locked (installed) versions differ: {differing}"
