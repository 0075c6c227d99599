"""The machine and software stack that compute results, and a key of what can change them.

Results agree bitwise on one machine and software stack, but only within a small tolerance across
machines: glibc picks FMA-compiled variants of exp, log, sin and cos on CPUs with FMA and AVX2,
and numba compiles for the host CPU, so another CPU can round the last bits differently.
:func:`machine_record` describes the computing machine so that results from different machines
are said to be so (the random-activation study records it per chunk); :func:`platform_key`
condenses the fields that can change results into a short digest::

    from brake_env.machine import machine_record, platform_key
    platform_key(machine_record())     # e.g. '3f2a9c0d1e4b'
"""

from __future__ import annotations

import copy
import functools
import hashlib
import importlib
import json
import os
import platform
from collections.abc import Iterable
from pathlib import Path
from typing import Any

__all__ = ["X86_64_LEVELS", "glibc_feature_names", "isa_level_from_flags", "machine_record",
           "platform_key"]

_V2 = frozenset({"cx16", "lahf_lm", "popcnt", "sse4_1", "sse4_2", "ssse3"})
# /proc/cpuinfo names LZCNT "abm"
_V3 = _V2 | {"avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe", "xsave"}
_V4 = _V3 | {"avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl"}

X86_64_LEVELS: tuple[tuple[str, frozenset[str]], ...] = (
    ("x86-64-v4", _V4),
    ("x86-64-v3", _V3),
    ("x86-64-v2", _V2),
)
"""The x86-64 psABI microarchitecture levels above the baseline v1, highest first, as the
/proc/cpuinfo flags each needs."""

CPUINFO = Path("/proc/cpuinfo")

_PACKAGES = ("numpy", "scipy", "numba", "llvmlite", "pandas", "pyarrow")
"""Packages whose versions enter the results: array maths, the JIT and its LLVM, the tables."""

_INFORMATIVE_FIELDS = ("cpu_model",)
"""Fields left out of :func:`platform_key`: they tell machines apart for a reader, but two CPUs
of one ISA level and numba target run the same code paths."""


def isa_level_from_flags(flags: Iterable[str]) -> str:
    """The x86-64 microarchitecture level ("x86-64-v1" .. "x86-64-v4") of a CPU with these
    /proc/cpuinfo flags: the highest level all of whose features are present."""
    present = set(flags)
    for level, needed in X86_64_LEVELS:
        if needed <= present:
            return level
    return "x86-64-v1"


def _cpuinfo() -> dict[str, str]:
    """The first processor's entries of /proc/cpuinfo (empty where there is none)."""
    try:
        text = CPUINFO.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return {}
    info: dict[str, str] = {}
    for line in text.split("\n\n", 1)[0].splitlines():
        name, sep, value = line.partition(":")
        if sep:
            info.setdefault(name.strip(), value.strip())
    return info


def _versions() -> dict[str, str]:
    """Versions of brake_env, Python and the packages of :data:`_PACKAGES`."""
    import brake_env

    versions = {"brake_env": brake_env.__version__, "python": platform.python_version()}
    for name in _PACKAGES:
        try:
            versions[name] = importlib.import_module(name).__version__
        except ImportError:
            versions[name] = "not installed"
    return versions


def glibc_feature_names() -> tuple[str, str]:
    """How this glibc's ``glibc.cpu.hwcaps`` tunable names FMA and AVX2: ``FMA``, ``AVX2`` from
    release 2.33 on, ``FMA_Usable``, ``AVX2_Usable`` before (a name it does not know, it
    ignores)."""
    library, version = platform.libc_ver()
    try:
        release = tuple(int(part) for part in version.split(".")[:2])
    except ValueError:
        release = (0, 0)
    if library == "glibc" and release < (2, 33):
        return "FMA_Usable", "AVX2_Usable"
    return "FMA", "AVX2"


def _libm_fma(flags: Iterable[str]) -> bool:
    """Whether glibc's math functions run their FMA-compiled variants: the CPU has FMA and AVX2
    and ``GLIBC_TUNABLES`` does not mask either from glibc (``glibc.cpu.hwcaps=-FMA``, the way
    tests/test_machine_independence.py takes the other path; in this glibc's spelling,
    :func:`glibc_feature_names`)."""
    if not {"fma", "avx2"} <= set(flags):
        return False
    known = {name.upper() for name in glibc_feature_names()}
    for tunable in os.environ.get("GLIBC_TUNABLES", "").split(":"):
        name, _, value = tunable.partition("=")
        if name == "glibc.cpu.hwcaps":
            masked = {item[1:].upper() for item in value.split(",") if item.startswith("-")}
            if masked & known:
                return False
    return True


@functools.cache
def _record() -> dict[str, Any]:
    import llvmlite.binding
    import numba

    info = _cpuinfo()
    machine = platform.machine()
    flags = info.get("flags", "").split()
    x86 = machine.lower() in ("x86_64", "amd64")
    return {
        # the instruction set the code is compiled for and runs on
        "machine": machine,
        # informative: names the machine for a reader
        "cpu_model": info.get("model name") or platform.processor() or "unknown",
        # which vector instructions numba and the math libraries may use (without flags, e.g.
        # off Linux, the level is not known and the machine name stands for it)
        "isa_level": isa_level_from_flags(flags) if x86 and flags else machine,
        # glibc's exp/log/sin/cos use their FMA-compiled variants exactly when both are there
        "libm_fma": _libm_fma(flags),
        # the kernel release does not compute; the system selects the math library off glibc
        "os": f"{platform.system()} {platform.release()}".strip(),
        # the math library's version: its functions can round differently across releases
        "libc": " ".join(part for part in platform.libc_ver() if part),
        # the CPU numba's JIT generates machine code for, and the features it may use
        "numba_cpu": numba.config.CPU_NAME or llvmlite.binding.get_host_cpu_name(),
        "numba_cpu_features": numba.config.CPU_FEATURES or "host",
        # Intel SVML vector maths replaces LLVM's when numba finds it
        "numba_svml": bool(numba.config.USING_SVML),
        "versions": _versions(),
    }


def machine_record() -> dict[str, Any]:
    """The machine and software stack of this process, JSON-able (a fresh copy of a record
    computed once per process): ``machine``, ``cpu_model``, ``isa_level``, ``libm_fma``, ``os``,
    ``libc``, ``numba_cpu``, ``numba_cpu_features``, ``numba_svml`` and ``versions``
    (brake_env, python, numpy, scipy, numba, llvmlite, pandas, pyarrow)."""
    return copy.deepcopy(_record())


def platform_key(record: dict[str, Any]) -> str:
    """Short stable digest (12 hex digits of the sha256 of the canonical JSON) of the fields of a
    :func:`machine_record` that can change results.

    Every field counts except ``cpu_model``, which only names the machine (two CPU models of the
    same ISA level, FMA use and numba target run the same instructions), and the kernel release
    in ``os``, of which only the system name counts (the kernel does none of the arithmetic; the
    system selects the math library where glibc is not used).  So ``machine``, ``isa_level``,
    ``libm_fma``, the system, ``libc``, ``numba_cpu``, ``numba_cpu_features``, ``numba_svml``
    and every version do:
    results computed under equal keys are expected to agree bit for bit, under different keys
    only within the cross-machine tolerance.
    """
    fields = {name: value for name, value in record.items() if name not in _INFORMATIVE_FIELDS}
    fields["os"] = str(record.get("os", "")).partition(" ")[0]
    canonical = json.dumps(fields, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()[:12]
