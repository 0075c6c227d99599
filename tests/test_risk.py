"""Tests of brake_env.risk (the published Eq. 2 risk map) and brake_env.injury (injury risks):
import layering, Table 4 evaluated by hand, and the Kuppa logistic written out."""

from __future__ import annotations

import ast
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from spec_values import TABLE_4

import brake_env
from brake_env.injury import ankle_injury_probability
from brake_env.risk import PAPER_SOURCE, paper_risk_map

PACKAGE_DIR = Path(brake_env.__file__).resolve().parent
LOW_LEVEL_MODULES = ("risk.py", "injury.py")
FORBIDDEN = ("agents", "statsmodels")


# --- layering: brake_env.risk / brake_env.injury import nothing from agents or statsmodels ------


def test_importing_risk_and_injury_loads_no_agents_or_statsmodels() -> None:
    code = (
        "import json, sys\n"
        "import brake_env.risk, brake_env.injury\n"
        f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {FORBIDDEN!r})\n"
        "print(json.dumps(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=300)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def _imported_modules(path: Path, top_level_only: bool = False) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    names: set[str] = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


@pytest.mark.parametrize("filename", LOW_LEVEL_MODULES)
def test_risk_and_injury_sources_have_no_upward_or_statsmodels_import(filename: str) -> None:
    # Also catches imports inside functions, which the sys.modules check above cannot see.
    modules = _imported_modules(PACKAGE_DIR / filename)
    assert not {m for m in modules if m.split(".")[0] in FORBIDDEN}


@pytest.mark.parametrize("filename", LOW_LEVEL_MODULES)
def test_risk_and_injury_do_not_import_pandas_at_module_level(filename: str) -> None:
    modules = _imported_modules(PACKAGE_DIR / filename, top_level_only=True)
    assert not {m for m in modules if m.split(".")[0] == "pandas"}


# --- the published map against Table 4 evaluated by hand --------------------------------------

TABLE4_BY_HAND = TABLE_4


def test_paper_risk_map_predict_matches_table4_by_hand() -> None:
    BF, HD, KA = 600.0, 0.12, -70.0  # inside the domain of validity
    p = paper_risk_map().predict(BF, HD, KA)
    assert not bool(p.outside_domain)
    for name, c in TABLE4_BY_HAND.items():
        expected = (c["a0"] + c["b1"] * BF + c["b2"] * HD + c["b3"] * KA
                    + c["c12"] * BF * HD + c["c13"] * BF * KA + c["c23"] * HD * KA
                    + c["c11"] * BF**2 + c["c22"] * HD**2 + c["c33"] * KA**2)
        assert float(p.raw[name]) == pytest.approx(expected, rel=1e-12, abs=1e-9), name
        assert float(getattr(p, name)) == pytest.approx(max(expected, 0.0), rel=1e-12,
                                                        abs=1e-9), name
        assert bool(p.negative[name]) is (expected < 0.0)


def test_paper_risk_map_source_and_fresh_object_per_call() -> None:
    first = paper_risk_map()
    assert first.source == PAPER_SOURCE == "Hardin et al. 2004, Table 4"
    assert all(not f.is_fitted for f in first.fits.values())
    # Cached coefficients must not leak mutable state between callers.
    first.fits.pop("F_RF")
    second = paper_risk_map()
    assert second is not first and set(second.fits) == {"F_RF", "F_CF", "F_AJ"}
    with pytest.raises(ValueError):
        second["F_CF"].coefficients[0] = 0.0


# --- the Kuppa et al. (2001) logistic written out --------------------------------------------


def kuppa_by_hand(force_kn: float) -> float:
    return 1.0 / (1.0 + math.exp(4.572 - 0.670 * force_kn))


def test_ankle_injury_probability_is_one_half_at_kuppa_midpoint() -> None:
    f50_kn = 4.572 / 0.670
    assert kuppa_by_hand(f50_kn) == pytest.approx(0.5, abs=1e-15)
    assert ankle_injury_probability(f50_kn * 1000.0) == pytest.approx(0.5, abs=1e-12)


def test_ankle_injury_probability_matches_logistic_at_two_forces() -> None:
    for force_n in (3000.0, 9000.0):
        assert ankle_injury_probability(force_n) == pytest.approx(
            kuppa_by_hand(force_n / 1000.0), rel=1e-12
        )
    p = ankle_injury_probability(np.array([3000.0, 9000.0]))
    np.testing.assert_allclose(p, [kuppa_by_hand(3.0), kuppa_by_hand(9.0)], rtol=1e-12)
