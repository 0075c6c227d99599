"""Tests of the machine record (brake_env.machine): the x86-64 level of a flag set, the record
read from a /proc/cpuinfo, and the platform key of the fields that can change results."""

from __future__ import annotations

import json
import re

import llvmlite.binding
import numba
import pytest

from brake_env import machine
from brake_env.machine import isa_level_from_flags, machine_record, platform_key

BASELINE = {"fpu", "cmov", "cx8", "fxsr", "mmx", "syscall", "sse", "sse2", "lm"}
V2 = BASELINE | {"cx16", "lahf_lm", "popcnt", "sse4_1", "sse4_2", "ssse3"}
V3 = V2 | {"avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe", "xsave"}
V4 = V3 | {"avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl"}

# The first processor of a Linux /proc/cpuinfo of an AVX-512 server (flags shortened).
CPUINFO_V4 = f"""processor\t: 0
vendor_id\t: GenuineIntel
model name\t: Intel(R) Xeon(R) Platinum 8375C CPU @ 2.90GHz
flags\t\t: {" ".join(sorted(V4))}

processor\t: 1
model name\t: a second processor that is not read
flags\t\t: fpu
"""
CPUINFO_ARM = """processor\t: 0
BogoMIPS\t: 243.75
Features\t: fp asimd evtstrm aes pmull sha1 sha2 crc32 atomics fphp asimdhp
CPU implementer\t: 0x41
"""


def test_isa_levels_of_flag_sets():
    assert isa_level_from_flags(BASELINE) == "x86-64-v1"
    assert isa_level_from_flags(V2) == "x86-64-v2"
    assert isa_level_from_flags(V3) == "x86-64-v3"
    assert isa_level_from_flags(V4) == "x86-64-v4"
    # A level needs every one of its features: without LZCNT (cpuinfo "abm") no v3, without
    # AVX512VL no v4, and AVX-512 without the v3 features is still v2.
    assert isa_level_from_flags(V3 - {"abm"}) == "x86-64-v2"
    assert isa_level_from_flags(V4 - {"avx512vl"}) == "x86-64-v3"
    assert isa_level_from_flags(V2 | (V4 - V3)) == "x86-64-v2"
    assert isa_level_from_flags(V2 - {"popcnt"}) == "x86-64-v1"
    assert isa_level_from_flags(iter(sorted(V3))) == "x86-64-v3"  # any iterable


@pytest.fixture
def fresh_record(monkeypatch):
    """machine_record recomputed under the test's patches, and again afterwards."""
    machine._record.cache_clear()
    yield monkeypatch
    machine._record.cache_clear()


def test_record_from_an_x86_cpuinfo(fresh_record, tmp_path):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text(CPUINFO_V4)
    fresh_record.setattr(machine, "CPUINFO", cpuinfo)
    fresh_record.setattr(machine.platform, "machine", lambda: "x86_64")
    record = machine_record()
    assert record["cpu_model"] == "Intel(R) Xeon(R) Platinum 8375C CPU @ 2.90GHz"
    assert record["isa_level"] == "x86-64-v4"
    assert record["libm_fma"] is True
    # glibc's FMA-compiled maths needs both: neither AVX2 without FMA nor FMA without AVX2
    for flag in ("fma", "avx2"):
        cpuinfo.write_text(CPUINFO_V4.replace(f" {flag} ", " "))
        machine._record.cache_clear()
        assert machine_record()["libm_fma"] is False, flag


def test_record_from_an_arm_cpuinfo_and_without_one(fresh_record, tmp_path):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text(CPUINFO_ARM)
    fresh_record.setattr(machine, "CPUINFO", cpuinfo)
    fresh_record.setattr(machine.platform, "machine", lambda: "aarch64")
    fresh_record.setattr(machine.platform, "processor", lambda: "")
    record = machine_record()
    assert record["isa_level"] == "aarch64" and record["libm_fma"] is False
    assert record["cpu_model"] == "unknown"
    # No /proc/cpuinfo (another system): platform.processor() names the CPU, and an x86-64 level
    # is not guessed from missing flags.
    fresh_record.setattr(machine, "CPUINFO", tmp_path / "missing")
    fresh_record.setattr(machine.platform, "machine", lambda: "x86_64")
    fresh_record.setattr(machine.platform, "processor", lambda: "Intel64 Family 6")
    machine._record.cache_clear()
    record = machine_record()
    assert record["cpu_model"] == "Intel64 Family 6" and record["isa_level"] == "x86_64"


def test_record_is_json_able_and_stable():
    record = machine_record()
    assert set(record) == {"machine", "cpu_model", "isa_level", "libm_fma", "os", "libc",
                           "numba_cpu", "numba_cpu_features", "numba_svml", "versions"}
    assert set(record["versions"]) == {"brake_env", "python", "numpy", "scipy", "numba",
                                       "llvmlite", "pandas", "pyarrow"}
    assert json.loads(json.dumps(record, allow_nan=False)) == record
    assert record["numba_cpu"] == (numba.config.CPU_NAME
                                   or llvmlite.binding.get_host_cpu_name())
    assert record["versions"]["numba"] == numba.__version__
    # A caller that edits its copy changes nobody else's.
    record["versions"]["numpy"] = "edited"
    assert machine_record()["versions"]["numpy"] != "edited"
    assert machine_record() == machine_record()
    assert platform_key(machine_record()) == platform_key(machine_record())


def test_platform_key_follows_the_fields_that_change_results():
    record = machine_record()
    key = platform_key(record)
    assert re.fullmatch(r"[0-9a-f]{12}", key)

    def changed(**fields):
        other = json.loads(json.dumps(record))
        for name, value in fields.items():
            if name in other["versions"]:
                other["versions"][name] = value
            else:
                other[name] = value
        return platform_key(other)

    for fields in ({"numpy": "0.0.1"}, {"numba": "0.0.1"}, {"brake_env": "9.9"},
                   {"isa_level": "x86-64-v1"}, {"libm_fma": not record["libm_fma"]},
                   {"numba_cpu": record["numba_cpu"] + "-other"}, {"libc": "glibc 1.0"},
                   {"os": "Darwin " + record["os"].partition(" ")[2]}):
        assert changed(**fields) != key, fields
    # The CPU's name and the kernel release do not enter the arithmetic.
    assert changed(cpu_model="another name") == key
    assert changed(os=record["os"].partition(" ")[0] + " 0.0-other-kernel") == key
    # Key order does not matter (canonical JSON).
    assert platform_key(dict(reversed(list(record.items())))) == key


@pytest.mark.parametrize(("libc", "tunables", "fma"), [
    (("glibc", "2.36"), "", True),
    (("glibc", "2.36"), "glibc.cpu.hwcaps=-AVX2,-FMA", False),
    (("glibc", "2.36"), "glibc.cpu.hwcaps=-FMA", False),
    (("glibc", "2.36"), "glibc.malloc.check=0:glibc.cpu.hwcaps=-AVX512F", True),
    (("glibc", "2.36"), "glibc.cpu.hwcaps=-AVX2_Usable", True),
    (("glibc", "2.31"), "glibc.cpu.hwcaps=-AVX2_Usable,-FMA_Usable", False),
    (("glibc", "2.31"), "glibc.cpu.hwcaps=-AVX2,-FMA", True),
])
def test_libm_fma_follows_glibc_tunables(monkeypatch, libc, tunables, fma):
    """glibc's tunables can mask FMA or AVX2 from its choice of math functions, in the spelling
    of its release (a name it does not know, it ignores); the record says which variant
    runs."""
    from brake_env.machine import _libm_fma

    monkeypatch.setattr(machine.platform, "libc_ver", lambda: libc)
    monkeypatch.setenv("GLIBC_TUNABLES", tunables)
    assert _libm_fma({"fma", "avx2", "sse2"}) is fma
    assert _libm_fma({"avx2"}) is False
