"""How far the simulator's results move when the libraries under it take another code path.

On one machine, each *variant* switches one code path that differs between CPUs:

* ``glibc_nofma``: glibc's libm without its FMA/AVX2 variants of exp, log, pow, sin and cos
  (``GLIBC_TUNABLES=glibc.cpu.hwcaps=-AVX2,-FMA,-AVX``), the machine dependence that remains;
* ``openblas_prescott``: OpenBLAS's Prescott kernels (``OPENBLAS_CORETYPE=Prescott``);
* ``numba_generic``: numba's JIT for a generic x86-64 (``NUMBA_CPU_NAME=generic``);
* ``numpy_nosimd``: numpy without its dispatched SIMD loops (``NPY_DISABLE_CPU_FEATURES`` set to
  every target in numpy's ``__cpu_dispatch__``; numpy refuses its baseline features and ignores
  names that are not dispatch targets);
* ``all_at_once``: all four switches together;

and ``default`` is none of them.  The working tree's code (``brake_env``, ``agents``, ``tests``) is
copied once into a snapshot under /tmp, so every variant runs the same code even while the tree
is being edited.  Each variant runs this script as a worker (``--worker``) on that snapshot in a
fresh subprocess, with ``BRAKE_ENV_CACHE=""`` (no seated state carried over from disk) and a fresh
``NUMBA_CACHE_DIR`` of its own.  A worker computes the seated state (30 floats, t = 2 s); the
first N trials of the study's stimulations (``draw_stimulations(N, 0)``, crash of the accepted
ones); for the first M of them the full state at impact and at the F_AJ peak (recorded trials);
and the golden environment rollouts of ``tests/golden_rollouts.py``.

Every variant is compared with ``default``: per quantity group the largest and the median
absolute and relative difference, the relative one taken against max(|a|, |b|, floor x scale)
with ``scale`` the largest magnitude of the quantity's column in ``default`` (``--floor``,
default 1e-9); how many values differ at all; how many trials changed ``accepted`` or another
flag; peak-time shifts in seconds and in crash steps (``integrator.max_step_crash``).  Values are
also measured against a coarser floor (``--tolerance-floor``, default 1e-6 x scale), from which
cross-machine tolerances are recommended, a tenfold margin over every variant: one for the golden
rollouts, one for trial tables (with the trials that exceed the golden rollouts' one).  Once,
the pre-fix code (``--pre-fix-commit``, checked out into a temporary git worktree) is measured for
``default`` against ``openblas_prescott``: the divergence that the BLAS/LAPACK dependence caused
before it was removed.

Run from the repository root (two to three minutes per variant at N = 2000 on two cores)::

    python benchmarks/measure_divergence.py
    python benchmarks/measure_divergence.py --trials 200 --records 10 --no-pre-fix  # quick look

It writes ``benchmarks/results/divergence.json`` and prints a summary.  Worker outputs are kept
in ``--work-dir``; ``--reuse`` takes those already there that ran the same code (same digest) on
the same N and M instead of running them again, so an interrupted measurement is completed by
running it again with ``--reuse``.
"""

from __future__ import annotations

import argparse
import ctypes
import hashlib
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULT_PATH = ROOT / "benchmarks" / "results" / "divergence.json"
PRE_FIX_COMMIT = "9213d8a"
PRE_FIX_VARIANTS = ("default", "openblas_prescott")
SWITCH_VARIABLES = ("GLIBC_TUNABLES", "OPENBLAS_CORETYPE", "NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES",
                    "NPY_DISABLE_CPU_FEATURES", "NPY_ENABLE_CPU_FEATURES")
"""Variables a variant may set; they are removed from the inherited environment of every
worker, so ``default`` is the machine's own code path."""
CODE_DIRS = ("brake_env", "agents", "tests")
"""What a worker imports from its code root (the snapshot or the pre-fix worktree)."""
CODE_IGNORE = ("__pycache__", "*.pyc", "*.nbi", "*.nbc")
GOLDEN_VALUE_GROUPS = ("golden_observations", "golden_rewards", "golden_info")
TABLE_VALUE_GROUPS = ("seated_state", "impact_state", "peak_F_AJ_state", "pre_impact", "peaks")
VALUE_GROUPS = TABLE_VALUE_GROUPS + GOLDEN_VALUE_GROUPS
"""Groups of values (not times), measured by a relative tolerance."""
TIME_GROUPS = ("peak_times", "golden_info_peak_times")
TRIAL_THRESHOLDS = tuple(10.0 ** -k for k in range(15, 0, -1))
"""Relative differences (at the tolerance floor) for which the trials exceeding them are
counted: every power of ten, as the recommended tolerances are."""
SUMMARY_THRESHOLDS = ("1e-12", "1e-09", "1e-06", "0.0001", "0.01")


def numpy_dispatch_targets() -> list[str]:
    """numpy's dispatched SIMD targets on this build (what ``NPY_DISABLE_CPU_FEATURES`` may
    name)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__

    return list(__cpu_dispatch__)


def variant_switches() -> dict[str, dict[str, str]]:
    """The environment switches of each variant."""
    single = {
        "glibc_nofma": {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX"},
        "openblas_prescott": {"OPENBLAS_CORETYPE": "Prescott"},
        "numba_generic": {"NUMBA_CPU_NAME": "generic"},
        "numpy_nosimd": {"NPY_DISABLE_CPU_FEATURES": " ".join(numpy_dispatch_targets())},
    }
    together = {k: v for switches in single.values() for k, v in switches.items()}
    return {"default": {}, **single, "all_at_once": together}


# --- worker ------------------------------------------------------------------------------------

def code_fingerprint(root: Path) -> str:
    """Digest of every file of :data:`CODE_DIRS` under ``root`` (caches excluded)."""
    h = hashlib.sha256()
    for directory in CODE_DIRS:
        for path in sorted((root / directory).rglob("*")):
            if path.is_file() and not any(path.match(p) or p in path.parts for p in CODE_IGNORE):
                h.update(str(path.relative_to(root)).encode())
                h.update(path.read_bytes())
    return h.hexdigest()[:16]


def flatten(value: Any, path: str = "") -> dict[str, Any]:
    """The leaves of a nested JSON-able structure, keyed by their '/'-joined path."""
    if isinstance(value, dict):
        items = value.items()
    elif isinstance(value, list):
        items = enumerate(value)
    else:
        return {path: value}
    out: dict[str, Any] = {}
    for key, item in items:
        out.update(flatten(item, f"{path}/{key}" if path else str(key)))
    return out


def openblas_cores() -> dict[str, str]:
    """The core type that each OpenBLAS loaded in this process chose (file name -> core)."""
    with open("/proc/self/maps", encoding="utf-8") as maps:
        libs = sorted({line.split()[-1] for line in maps if "openblas" in line.lower()
                       and line.rstrip().endswith(".so")})
    cores = {}
    for lib in libs:
        handle = ctypes.CDLL(lib)
        for symbol in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename",
                       "openblas_get_corename64_", "openblas_get_corename"):
            if hasattr(handle, symbol):
                getter = getattr(handle, symbol)
                getter.restype = ctypes.c_char_p
                cores[Path(lib).name] = getter().decode()
                break
    return cores


def run_worker(variant: str, out: Path, n_trials: int, n_records: int) -> None:
    """Compute the workload of one variant and write it to ``out`` (JSON, exact floats)."""
    import numba
    from numpy._core._multiarray_umath import __cpu_features__

    import brake_env
    from agents.baseline import draw_stimulations
    from brake_env.params import COORDINATE_NAMES, MUSCLE_NAMES, ModelParams
    from brake_env.simulator.protocol import PEAK_NAMES, PRE_IMPACT_NAMES, STIMULATION_COLUMNS
    from brake_env.simulator.seated import seated_state
    from brake_env.simulator.trial import simulate_trial, simulate_trials

    timings = {}
    start = time.perf_counter()
    seated = seated_state()
    timings["seated_s"] = time.perf_counter() - start

    start = time.perf_counter()
    stimulations = draw_stimulations(n_trials, 0)
    table = simulate_trials(stimulations, crash="accepted")
    timings["trials_s"] = time.perf_counter() - start

    start = time.perf_counter()
    nan_state = [math.nan] * len(seated)
    impact, at_peak, peak_offsets = [], [], []
    for u in stimulations[:n_records]:
        result = simulate_trial(u, record=True)
        rec = result.record
        impact.append(nan_state if result.impact_state is None
                      else rec.state[rec.impact_index].tolist())
        t_peak = result.peaks.get("t_F_AJ", math.nan)
        if math.isfinite(t_peak):
            target = rec.time[rec.impact_index] + t_peak
            k = rec.impact_index + int(np.argmin(np.abs(rec.time[rec.impact_index:] - target)))
            at_peak.append(rec.state[k].tolist())
            peak_offsets.append(float(rec.time[k] - target))
        else:
            at_peak.append(nan_state)
    timings["records_s"] = time.perf_counter() - start

    start = time.perf_counter()
    sys.path.insert(0, str(Path(brake_env.__file__).resolve().parents[1] / "tests"))
    from golden_rollouts import rollouts

    golden = flatten(rollouts())
    timings["golden_s"] = time.perf_counter() - start

    float_columns = [c for c in table.columns if table[c].dtype.kind == "f"]
    state_names = (list(COORDINATE_NAMES) + [f"d_{name}" for name in COORDINATE_NAMES]
                   + [f"lce_{m}" for m in MUSCLE_NAMES] + [f"act_{m}" for m in MUSCLE_NAMES])
    meta = {
        "variant": variant,
        "trials": n_trials,
        "records": n_records,
        "brake_env_file": brake_env.__file__,
        "code_fingerprint": code_fingerprint(Path(brake_env.__file__).resolve().parents[1]),
        "golden_rollouts_file": sys.modules["golden_rollouts"].__file__,
        "switches": {k: os.environ[k] for k in SWITCH_VARIABLES if k in os.environ},
        "numpy_simd_targets_on": [t for t in numpy_dispatch_targets() if __cpu_features__.get(t)],
        "numba_cpu_name": numba.config.CPU_NAME,
        "openblas_cores": openblas_cores(),
        "max_step_crash": ModelParams().integrator.max_step_crash,
        "state_names": state_names,
        "columns": {"stimulation": list(STIMULATION_COLUMNS), "pre_impact": list(PRE_IMPACT_NAMES),
                    "peaks": list(PEAK_NAMES), "peak_times": [f"t_{n}" for n in PEAK_NAMES],
                    "flags": [c for c in table.columns if c not in float_columns]},
        "peak_F_AJ_sample_offset_max_s": max((abs(x) for x in peak_offsets), default=0.0),
        "timings": timings,
    }
    data = {"meta": meta, "seated_state": seated.tolist(), "impact_state": impact,
            "peak_F_AJ_state": at_peak, "table": {c: table[c].tolist() for c in table.columns},
            "golden": golden}
    out.write_text(json.dumps(data), encoding="utf-8")


# --- comparison --------------------------------------------------------------------------------

def column_scale(values: np.ndarray) -> np.ndarray:
    """Largest finite magnitude of each column (axis 0) of ``values``."""
    finite = np.where(np.isfinite(values), np.abs(values), 0.0)
    return finite.max(axis=0) if finite.size else np.zeros(values.shape[1:])


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)


def _stat(func: Any, values: np.ndarray) -> float:
    return float(func(values)) if values.size else 0.0


def relative(a: np.ndarray, b: np.ndarray, scale: np.ndarray, floor: float) -> np.ndarray:
    """Elementwise |a - b| / max(|a|, |b|, floor x scale); 0 where a or b is not finite."""
    both = np.isfinite(a) & np.isfinite(b)
    a, b = np.where(both, a, 0.0), np.where(both, b, 0.0)
    return _ratio(np.abs(a - b), np.maximum(np.maximum(np.abs(a), np.abs(b)), floor * scale))


def compare(a: np.ndarray, b: np.ndarray, scale: np.ndarray, floor: float,
            tolerance_floor: float) -> dict[str, Any]:
    """Differences of ``b`` from ``a`` (same shape), relative to max(|a|, |b|, floor x scale);
    ``worst_index`` is the flat index of the largest relative difference."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    scale = np.broadcast_to(scale, a.shape)
    equal = (a.view(np.int64) == b.view(np.int64)) | (np.isnan(a) & np.isnan(b))
    both = np.isfinite(a) & np.isfinite(b)
    diff = np.abs(a[both] - b[both])
    rel = relative(a, b, scale, floor)[both]
    rel_tolerance = relative(a, b, scale, tolerance_floor)[both]
    differing = ~equal[both]
    worst = int(np.flatnonzero(both)[np.argmax(rel)]) if rel.size else None
    return {
        "n_values": int(a.size),
        "n_differ": int(np.count_nonzero(~equal)),
        "n_finite_mismatch": int(np.count_nonzero(np.isfinite(a) != np.isfinite(b))),
        "max_abs": _stat(np.max, diff),
        "median_abs": _stat(np.median, diff),
        "max_rel": _stat(np.max, rel),
        "median_rel": _stat(np.median, rel),
        "median_abs_of_differing": _stat(np.median, diff[differing]),
        "median_rel_of_differing": _stat(np.median, rel[differing]),
        "max_rel_at_tolerance_floor": _stat(np.max, rel_tolerance),
        "max_abs_over_scale": _stat(np.max, _ratio(diff, scale[both])),
        "worst_index": worst,
    }


def with_steps(stats: dict[str, Any], step: float) -> dict[str, Any]:
    """Add the largest shift in crash steps to the stats of peak times."""
    return {**stats, "max_abs_steps": stats["max_abs"] / step}


def compare_states(base: dict, other: dict, floor: float, tolerance_floor: float
                   ) -> dict[str, Any]:
    """Seated, impact and F_AJ-peak states; the scale of each state component is its largest
    magnitude over all the states of ``base``."""
    names = base["meta"]["state_names"]
    groups = {"seated_state": np.array(base["seated_state"])[None, :],
              "impact_state": np.array(base["impact_state"], dtype=np.float64),
              "peak_F_AJ_state": np.array(base["peak_F_AJ_state"], dtype=np.float64)}
    scale = column_scale(np.vstack(list(groups.values())))
    out = {}
    for name, a in groups.items():
        b = np.array(other[name], dtype=np.float64).reshape(a.shape)
        stats = compare(a, b, scale, floor, tolerance_floor)
        if stats["worst_index"] is not None:
            row, col = divmod(stats["worst_index"], len(names))
            stats["worst"] = {"record": row, "component": names[col],
                              "default": float(a[row, col]), "variant": float(b[row, col])}
        out[name] = stats
    return out


def table_columns(data: dict, names: list[str]) -> np.ndarray:
    """Columns ``names`` of a worker's trial table as an (N, len(names)) float array."""
    return np.array([data["table"][c] for c in names], dtype=np.float64).T


def compare_table(base: dict, other: dict, floor: float, tolerance_floor: float
                  ) -> tuple[dict[str, Any], dict[str, Any]]:
    """Float column groups of the trial table (group stats and per column), and the flags."""
    columns = base["meta"]["columns"]
    step = base["meta"]["max_step_crash"]
    groups: dict[str, Any] = {}
    for group in ("stimulation", "pre_impact", "peaks", "peak_times"):
        names = columns[group]
        a, b = table_columns(base, names), table_columns(other, names)
        scale = column_scale(a)
        stats = compare(a, b, scale, floor, tolerance_floor)
        if stats["worst_index"] is not None:
            trial, col = divmod(stats["worst_index"], len(names))
            stats["worst"] = {"trial": trial, "column": names[col],
                              "default": float(a[trial, col]), "variant": float(b[trial, col])}
        per_column = {name: compare(a[:, k], b[:, k], scale[k], floor, tolerance_floor)
                      for k, name in enumerate(names)}
        if group == "peak_times":
            stats = with_steps(stats, step)
            per_column = {k: with_steps(v, step) for k, v in per_column.items()}
            stats["n_trials_shifted"] = int(np.count_nonzero(
                np.any((a != b) & ~(np.isnan(a) & np.isnan(b)), axis=1)))
        for col_stats in per_column.values():
            del col_stats["worst_index"]
        groups[group] = {**stats, "columns": per_column}
    changed = {c: np.array(base["table"][c], dtype=object) != np.array(other["table"][c],
                                                                          dtype=object)
               for c in columns["flags"]}
    flags = {
        "accepted_flipped": int(np.count_nonzero(changed["accepted"])),
        "trials_with_any_flag_changed": int(np.count_nonzero(np.any(list(changed.values()),
                                                                    axis=0))),
        "changed_per_column": {c: int(np.count_nonzero(v)) for c, v in changed.items()},
    }
    return groups, flags


def compare_trials(base: dict, other: dict, tolerance_floor: float) -> dict[str, Any]:
    """Per trial, the worst relative difference (at the tolerance floor) of its pre-impact and
    peak values and its largest peak-time shift (crash steps): how many trials exceed each of
    :data:`TRIAL_THRESHOLDS` and fractions of a step, and the five worst trials."""
    columns = base["meta"]["columns"]
    names = columns["pre_impact"] + columns["peaks"]
    a, b = table_columns(base, names), table_columns(other, names)
    rel = relative(a, b, column_scale(a), tolerance_floor)
    worst_rel = rel.max(axis=1)
    t_a, t_b = table_columns(base, columns["peak_times"]), table_columns(other,
                                                                        columns["peak_times"])
    both = np.isfinite(t_a) & np.isfinite(t_b)
    shift = np.where(both, np.abs(t_a - t_b), 0.0).max(axis=1) / base["meta"]["max_step_crash"]
    worst = []
    for t in np.argsort(worst_rel)[::-1][:5]:
        if worst_rel[t] > 0:
            k = int(np.argmax(rel[t]))
            worst.append({"trial": int(t), "column": names[k], "rel": float(worst_rel[t]),
                          "default": float(a[t, k]), "variant": float(b[t, k])})
    return {
        "of": len(worst_rel),
        "worst_rel_of_pre_impact_and_peaks_above": {
            f"{t:g}": int(np.count_nonzero(worst_rel > t)) for t in TRIAL_THRESHOLDS},
        "worst_trials": worst,
        "peak_time_shift_steps_above": {
            f"{t:g}": int(np.count_nonzero(shift > t)) for t in (1e-3, 0.1, 1)},
    }


def golden_group(path: str) -> str:
    """The group of a float leaf of the golden rollouts."""
    parts = path.split("/")
    if "obs" in parts:
        return "golden_observations"
    if "reward" in parts:
        return "golden_rewards"
    if "info" in parts:
        if any(p.startswith("t_") for p in parts):
            return "golden_info_peak_times"
        return "golden_info"
    return "golden_other"


def golden_column(path: str) -> str:
    """The column of a golden leaf: its path with the step and episode indices wildcarded (the
    last component, an array element or key, is kept)."""
    parts = path.split("/")
    return "/".join(["*" if p.isdigit() else p for p in parts[:-1]] + parts[-1:])


def compare_golden(base: dict, other: dict, floor: float, tolerance_floor: float
                   ) -> dict[str, Any]:
    """Float leaves of the golden rollouts by group (scale per column), and the other leaves."""
    step = base["meta"]["max_step_crash"]
    a_leaves, b_leaves = base["golden"], other["golden"]
    common = [p for p in a_leaves if p in b_leaves]
    floats = [p for p in common if isinstance(a_leaves[p], float)
              and isinstance(b_leaves[p], float)]
    float_set = set(floats)
    nonfloat_changed = [p for p in common if p not in float_set and a_leaves[p] != b_leaves[p]]
    scales: dict[str, float] = {}
    for p in floats:
        key = golden_column(p)
        scales[key] = max(scales.get(key, 0.0), abs(a_leaves[p]))
    by_group: dict[str, list[str]] = {}
    for p in floats:
        by_group.setdefault(golden_group(p), []).append(p)
    groups = {}
    worst_overall: dict[str, Any] | None = None
    for group, paths in sorted(by_group.items()):
        a = np.array([a_leaves[p] for p in paths])
        b = np.array([b_leaves[p] for p in paths])
        scale = np.array([scales[golden_column(p)] for p in paths])
        stats = compare(a, b, scale, floor, tolerance_floor)
        k = stats.pop("worst_index")
        if k is not None:
            stats["worst"] = {"path": paths[k], "default": float(a[k]), "variant": float(b[k]),
                              "rel": stats["max_rel"], "group": group}
            if worst_overall is None or stats["max_rel"] > worst_overall["rel"]:
                worst_overall = stats["worst"]
        groups[group] = with_steps(stats, step) if group in TIME_GROUPS else stats
    return {
        "groups": groups,
        "worst_leaf": worst_overall,
        "n_leaves": len(a_leaves),
        "paths_only_in_default": len(set(a_leaves) - set(b_leaves)),
        "paths_only_in_variant": len(set(b_leaves) - set(a_leaves)),
        "nonfloat_leaves_changed": len(nonfloat_changed),
        "nonfloat_changed_examples": nonfloat_changed[:10],
    }


def compare_runs(base: dict, other: dict, floor: float, tolerance_floor: float
                 ) -> dict[str, Any]:
    """Everything of ``other`` against ``base``."""
    states = compare_states(base, other, floor, tolerance_floor)
    for stats in states.values():
        del stats["worst_index"]
    table_groups, flags = compare_table(base, other, floor, tolerance_floor)
    for stats in table_groups.values():
        del stats["worst_index"]
    golden = compare_golden(base, other, floor, tolerance_floor)
    groups = {**states, **table_groups, **golden["groups"]}
    bitwise = (all(g["n_differ"] == 0 for g in groups.values())
               and flags["trials_with_any_flag_changed"] == 0
               and golden["nonfloat_leaves_changed"] == 0
               and golden["paths_only_in_default"] == golden["paths_only_in_variant"] == 0)
    return {"bitwise_identical": bitwise, "groups": groups, "flags": flags,
            "trials": compare_trials(base, other, tolerance_floor),
            "golden": {k: v for k, v in golden.items() if k != "groups"}}


# --- driver ------------------------------------------------------------------------------------

def run_variant(label: str, variant: str, code_root: Path, args: argparse.Namespace
                ) -> dict[str, Any]:
    """The worker output of ``variant`` on the code at ``code_root`` (kept as
    ``work_dir/label.json``; reused with ``--reuse`` if it ran the same code and workload)."""
    path = args.work_dir / f"{label}.json"
    fingerprint = code_fingerprint(code_root)
    if args.reuse and path.is_file():
        data = json.loads(path.read_text(encoding="utf-8"))
        meta = data["meta"]
        if (meta["trials"], meta["records"], meta.get("code_fingerprint")) == (
                args.trials, args.records, fingerprint):
            print(f"[{label}] reused {path}", flush=True)
            return data
    env = {k: v for k, v in os.environ.items() if k not in SWITCH_VARIABLES}
    env.update(variant_switches()[variant])
    numba_cache = tempfile.mkdtemp(prefix=f"div_numba_{label}_", dir="/tmp")
    env.update(BRAKE_ENV_CACHE="", NUMBA_CACHE_DIR=numba_cache, PYTHONPATH=str(code_root))
    partial = path.with_suffix(".partial")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", variant, "--out",
           str(partial), "--trials", str(args.trials), "--records", str(args.records)]
    print(f"[{label}] running on {code_root} ...", flush=True)
    start = time.perf_counter()
    try:
        subprocess.run(cmd, env=env, cwd=code_root, check=True)
    finally:
        shutil.rmtree(numba_cache, ignore_errors=True)
    data = json.loads(partial.read_text(encoding="utf-8"))
    imported = Path(data["meta"]["brake_env_file"]).resolve()
    if (not imported.is_relative_to(code_root.resolve())
            or data["meta"]["code_fingerprint"] != fingerprint):
        raise RuntimeError(f"[{label}] ran {imported} (code {data['meta']['code_fingerprint']}), "
                           f"not the code at {code_root} ({fingerprint})")
    partial.replace(path)
    print(f"[{label}] done in {time.perf_counter() - start:.0f} s", flush=True)
    return data


def git(*arguments: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *arguments], check=True, capture_output=True,
                          text=True).stdout.strip()


def pre_fix_runs(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """The pre-fix variants, run on a temporary worktree of ``args.pre_fix_commit``."""
    git("worktree", "add", "--detach", str(args.worktree), args.pre_fix_commit)
    try:
        return {v: run_variant(f"pre_fix_{v}", v, args.worktree, args) for v in PRE_FIX_VARIANTS}
    finally:
        git("worktree", "remove", "--force", str(args.worktree))


def tenfold(measured: float) -> float:
    """The smallest power of ten at least ten times ``measured`` (1e-12 if it is 0)."""
    return 10.0 ** math.ceil(math.log10(10.0 * measured)) if measured > 0 else 1e-12


def tolerance(results: dict[str, dict[str, Any]], value_groups: tuple[str, ...],
              time_group: str, step: float, tolerance_floor: float) -> dict[str, Any]:
    """A cross-machine tolerance with at least a tenfold margin over the largest differences of
    ``results`` in ``value_groups`` (relative at the tolerance floor; also as a fraction of the
    column's scale alone), and peak times within twice the largest shift of ``time_group`` (at
    least one crash step)."""
    measured = max(r["groups"][g]["max_rel_at_tolerance_floor"] for r in results.values()
                   for g in value_groups if g in r["groups"])
    of_scale = max(r["groups"][g]["max_abs_over_scale"] for r in results.values()
                   for g in value_groups if g in r["groups"])
    steps = max(r["groups"][time_group]["max_abs_steps"] for r in results.values()
                if time_group in r["groups"])
    rtol = tenfold(measured)
    allowed_steps = max(1, math.ceil(2.0 * steps))
    return {
        "rule": ("|a - b| <= rtol * max(|a|, |b|, floor * scale), scale = the largest |value| of "
                 "the quantity's column in the record; peak times: |t_a - t_b| <= steps * "
                 "max_step_crash"),
        "rtol": rtol,
        "floor": tolerance_floor,
        "measured_max_rel": measured,
        "rtol_margin": rtol / measured if measured > 0 else None,
        "scale_rule": {
            "rule": "|a - b| <= tol * scale (the column's scale alone)",
            "tol": tenfold(of_scale),
            "measured_max_abs_over_scale": of_scale,
            "margin": tenfold(of_scale) / of_scale if of_scale > 0 else None},
        "peak_time_steps": allowed_steps,
        "peak_time_s": allowed_steps * step,
        "measured_max_peak_time_steps": steps,
        "peak_time_margin": allowed_steps / steps if steps > 0 else None,
        "groups": [*value_groups, time_group],
        "from_variants": sorted(results),
    }


def summary_lines(name: str, result: dict[str, Any]) -> list[str]:
    groups = result["groups"]
    if result["bitwise_identical"]:
        return [f"{name:<26} bitwise identical to default"]
    worst = result["golden"]["worst_leaf"]
    trials = result["trials"]
    above = trials["worst_rel_of_pre_impact_and_peaks_above"]
    lines = [f"{name:<26} DIFFERS: accepted flipped {result['flags']['accepted_flipped']}, "
             f"trials with a flag changed {result['flags']['trials_with_any_flag_changed']}",
             f"    of {trials['of']} trials, worst rel of pre-impact/peaks above "
             f"{ {t: above[t] for t in SUMMARY_THRESHOLDS} }, peak-time shift (steps) above "
             f"{trials['peak_time_shift_steps_above']}"]
    lines += [f"      trial {w['trial']}: {w['column']} rel {w['rel']:.2e} ({w['default']!r} vs "
              f"{w['variant']!r})" for w in trials["worst_trials"][:3]]
    for g in (*VALUE_GROUPS, *TIME_GROUPS):
        if g in groups:
            s = groups[g]
            extra = f"  (max {s['max_abs_steps']:.2f} steps)" if "max_abs_steps" in s else ""
            lines.append(f"    {g:<24} max rel {s['max_rel']:9.2e}  median rel "
                         f"{s['median_rel']:9.2e}  max abs {s['max_abs']:9.2e}  differ "
                         f"{s['n_differ']}/{s['n_values']}{extra}")
    if worst is not None:
        lines.append(f"    golden worst leaf {worst['path']} ({worst['group']}): rel "
                     f"{worst['rel']:.2e}, {worst['default']!r} vs {worst['variant']!r}")
    return lines


def machine() -> dict[str, Any]:
    cpu = next((line.split(":", 1)[1].strip() for line in
                Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines()
                if line.startswith("model name")), platform.processor())
    import numba

    return {"cpu": cpu, "cores": os.cpu_count(), "libc": os.confstr("CS_GNU_LIBC_VERSION"),
            "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__}


def drive(args: argparse.Namespace) -> None:
    args.work_dir.mkdir(parents=True, exist_ok=True)
    described = git("describe", "--always", "--dirty")
    snapshot = Path(tempfile.mkdtemp(prefix="div_snapshot_", dir="/tmp"))
    try:
        for directory in CODE_DIRS:
            shutil.copytree(ROOT / directory, snapshot / directory,
                            ignore=shutil.ignore_patterns(*CODE_IGNORE))
        runs = {v: run_variant(v, v, snapshot, args) for v in args.variants}
    finally:
        shutil.rmtree(snapshot)
    pre_fix = {} if args.no_pre_fix else pre_fix_runs(args)
    base = runs["default"]
    step = base["meta"]["max_step_crash"]
    compared = {v: compare_runs(base, runs[v], args.floor, args.tolerance_floor)
                for v in args.variants if v != "default"}
    output: dict[str, Any] = {
        "what": __doc__.split("\n\n")[0],
        "command": " ".join(sys.argv),
        "machine": machine(),
        "code": {"snapshot_of": str(ROOT), "git": described,
                 "fingerprint": base["meta"]["code_fingerprint"]},
        "settings": {"trials": args.trials, "records": args.records, "floor": args.floor,
                     "tolerance_floor": args.tolerance_floor, "max_step_crash": step,
                     "relative_difference": "|a - b| / max(|a|, |b|, floor * scale), scale = "
                     "largest |value| of the quantity's column in default"},
        "variants": {v: {"switches": variant_switches()[v], "worker": runs[v]["meta"],
                         **compared.get(v, {"bitwise_identical": True})}
                     for v in args.variants},
        "bitwise_identical_to_default": sorted(v for v, r in compared.items()
                                               if r["bitwise_identical"]),
    }
    if compared:
        golden = tolerance(compared, GOLDEN_VALUE_GROUPS, "golden_info_peak_times", step,
                           args.tolerance_floor)
        tables = tolerance(compared, TABLE_VALUE_GROUPS, "peak_times", step,
                           args.tolerance_floor)
        tables["trials_above_golden_rtol"] = {
            v: r["trials"]["worst_rel_of_pre_impact_and_peaks_above"][f"{golden['rtol']:g}"]
            for v, r in compared.items()}
        output["recommended_tolerance"] = {"golden_rollouts": golden, "trial_tables": tables}
    if pre_fix:
        old = compare_runs(pre_fix["default"], pre_fix["openblas_prescott"], args.floor,
                           args.tolerance_floor)
        output["pre_fix"] = {"commit": args.pre_fix_commit,
                             "workers": {v: d["meta"] for v, d in pre_fix.items()},
                             "openblas_prescott": old}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(output, indent=1, allow_nan=False) + "\n", encoding="utf-8")

    print(f"\nDivergence from default, N = {args.trials} trials, {args.records} records "
          f"(crash step {step} s):")
    for v, result in compared.items():
        print("\n".join(summary_lines(v, result)))
    if pre_fix:
        print(f"pre-fix ({args.pre_fix_commit}):")
        print("\n".join(summary_lines("openblas_prescott", output["pre_fix"]["openblas_prescott"])))
    for what, t in output.get("recommended_tolerance", {}).items():
        print(f"recommended tolerance, {what}: rtol {t['rtol']:.0e} on max(|a|, |b|, "
              f"{t['floor']:.0e} x column scale) (measured {t['measured_max_rel']:.2e}), peak "
              f"times {t['peak_time_steps']} steps = {t['peak_time_s']} s (measured "
              f"{t['measured_max_peak_time_steps']:.2f} steps)")
        print(f"    or |a - b| <= {t['scale_rule']['tol']:.0e} x column scale (measured "
              f"{t['scale_rule']['measured_max_abs_over_scale']:.2e})")
        if "trials_above_golden_rtol" in t:
            print(f"    trials beyond the golden rollouts' rtol: {t['trials_above_golden_rtol']}")
    print(f"wrote {args.out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=2000, help="N trials (default 2000)")
    parser.add_argument("--records", type=int, default=50,
                        help="recorded trials (the first M) for the impact and peak states")
    parser.add_argument("--variants", nargs="+", default=list(variant_switches()),
                        choices=list(variant_switches()), help="variants to run (with default)")
    parser.add_argument("--floor", type=float, default=1e-9,
                        help="relative-difference floor, as a fraction of the column's scale")
    parser.add_argument("--tolerance-floor", type=float, default=1e-6,
                        help="floor (fraction of the column's scale) of the recommended tolerance")
    parser.add_argument("--no-pre-fix", action="store_true", help="skip the pre-fix code")
    parser.add_argument("--pre-fix-commit", default=PRE_FIX_COMMIT)
    parser.add_argument("--worktree", type=Path, default=Path("/tmp/div_old"),
                        help="where the pre-fix commit is checked out (removed afterwards)")
    parser.add_argument("--work-dir", type=Path, default=Path("/tmp/brake_divergence"),
                        help="where the workers' outputs are kept")
    parser.add_argument("--reuse", action="store_true",
                        help="reuse worker outputs already in --work-dir")
    parser.add_argument("--out", type=Path, default=RESULT_PATH,
                        help="output JSON (a worker's output file with --worker)")
    parser.add_argument("--worker", metavar="VARIANT", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        run_worker(args.worker, args.out, args.trials, args.records)
        return
    if "default" not in args.variants:
        args.variants.insert(0, "default")
    drive(args)


if __name__ == "__main__":
    main()
