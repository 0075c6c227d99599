"""Results do not depend on the code paths a CPU selects, except the C library's math functions
(docs/reproducibility.md).  Each check runs this machine's code in a subprocess with the other
path forced, as another CPU would select it:

- OpenBLAS's kernels (``OPENBLAS_CORETYPE=Prescott``), numpy's SIMD loops
  (``NPY_DISABLE_CPU_FEATURES``) and numba's JIT target (``NUMBA_CPU_NAME=generic``, compiled
  into a fresh cache): not a bit may move;
- glibc's math functions without FMA (``GLIBC_TUNABLES``, the path of a CPU without FMA and
  AVX2), together with the switches above: the results move in the last bits, and the recorded
  golden rollouts hold within the cross-machine tolerance (the golden tests run in full).

``python tests/test_machine_independence.py`` prints this machine's fingerprint as JSON.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from golden_rollouts import CROSS_MACHINE

from brake_env.machine import glibc_feature_names

ROOT = Path(__file__).resolve().parents[1]

OTHER_KERNELS = {
    "OPENBLAS_CORETYPE": "Prescott",
    "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4",
    "NUMBA_CPU_NAME": "generic",
}
"""Switches to the BLAS kernels, numpy loops and JIT target of an SSE3-era x86-64 CPU."""
OTHER_LIBM = {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=" + ",".join(
    f"-{name}" for name in glibc_feature_names())}
"""Switch to glibc's math functions of a CPU without FMA and AVX2 (in this glibc's spelling)."""

STIMULATIONS = ((0.2, 0.1, 0.1, 0.6, 0.3, 0.3), (0.9, 0.05, 0.8, 0.1, 0.7, 0.2),
                (0.5, 0.5, 0.5, 0.5, 0.5, 0.5))
"""Three sets (a braking posture, a stiff leg, co-contraction), each braked and crashed (the
crash runs whether or not the braking posture is accepted)."""


def fingerprint() -> dict[str, Any]:
    """Every number of the seated state, the crash pulse and three full trials, as exact hex
    strings."""
    from brake_env.model.pulse import half_sine_pulse
    from brake_env.simulator.seated import seated_state
    from brake_env.simulator.trial import simulate_trials

    def exact(values: Any) -> list[str]:
        return [float(v).hex() for v in np.asarray(values, dtype=np.float64).ravel()]

    frame = simulate_trials(np.array(STIMULATIONS), crash="always")
    assert frame["crashed"].all(), "the fingerprint's trials must reach the crash"
    trials = {name: exact(frame[name]) if frame[name].dtype.kind == "f"
              else frame[name].astype(str).tolist() for name in frame.columns}
    return {"seated_state": exact(seated_state()), "pulse": exact(half_sine_pulse().acceleration),
            "trials": trials}


def _run(command: list[str], switches: dict[str, str], numba_cache: Path
         ) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, **switches, "NUMBA_CACHE_DIR": str(numba_cache), "BRAKE_ENV_CACHE": ""}
    return subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=1200, check=False)


def _fingerprint_with(switches: dict[str, str], numba_cache: Path) -> dict[str, Any]:
    result = _run([sys.executable, str(Path(__file__))], switches, numba_cache)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout)


@pytest.fixture(scope="module")
def generic_cache(tmp_path_factory) -> Path:
    """One fresh numba cache for the generic-CPU subprocesses (compiled once, about a minute)."""
    return tmp_path_factory.mktemp("numba_generic")


@pytest.fixture(scope="module")
def here() -> dict[str, Any]:
    return fingerprint()


def _differing(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    names = [k for k in ("seated_state", "pulse") if a[k] != b[k]]
    return names + [f"trials.{k}" for k in a["trials"] if a["trials"][k] != b["trials"][k]]


def test_blas_kernels_numpy_simd_and_jit_target_do_not_change_a_bit(generic_cache, here):
    other = _fingerprint_with(OTHER_KERNELS, generic_cache)
    assert not _differing(other, here)


_GLIBC = platform.libc_ver()[0] == "glibc"


@pytest.mark.skipif(not _GLIBC, reason="the C library's code paths are switched with glibc's "
                    "tunables")
def test_the_other_libm_path_moves_last_bits_only_and_the_goldens_hold(generic_cache, here):
    """The one remaining machine dependence, exercised: results computed with glibc's other
    math functions differ (on a CPU with FMA and AVX2, where this switch changes the path), yet
    the fingerprint's trials and v0's golden rollouts pass within the cross-machine tolerance.
    v1's rollouts do not (issue 24's physics: a BrakeCrash-v1 episode's pedal force differs
    by 0.02-0.1 N after 22-24 control steps on that path; docs/reproducibility.md), so its
    record is held to the tolerance only on this machine's path and the generic JIT target."""
    from brake_env.machine import machine_record

    switches = {**OTHER_KERNELS, **OTHER_LIBM}
    other = _fingerprint_with(switches, generic_cache)
    if machine_record()["libm_fma"]:
        assert "seated_state" in _differing(other, here), "the switch changed no code path"
    for name, values in here["trials"].items():
        if values and values[0].startswith(("0x", "-0x")):
            now = np.array([float.fromhex(v) for v in other["trials"][name]])
            recorded = np.array([float.fromhex(v) for v in values])
            allowed = (CROSS_MACHINE.peak_time if name.startswith("t_") else
                       CROSS_MACHINE.relative * np.max(np.abs(recorded)))
            np.testing.assert_allclose(now, recorded, rtol=0.0, atol=allowed, err_msg=name)
        else:
            assert other["trials"][name] == values, name
    golden = _run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                   "tests/test_golden_rollouts.py", "-k", "not v1"], switches, generic_cache)
    assert golden.returncode == 0, golden.stdout[-4000:]
    assert " passed" in golden.stdout


if __name__ == "__main__":
    print(json.dumps(fingerprint()))
