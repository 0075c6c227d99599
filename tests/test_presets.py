"""The parameter presets of the environment versions: v0 is the shipped snapshot of the defaults
of hash e4639343ee9465c2 plus every field added since (``ADDED_AFTER_V0``), v1 the defaults of
``ModelParams()``, and a partial override applies on top of a version's defaults."""

from __future__ import annotations

import hashlib
import json
from importlib import resources
from typing import Any

import pytest

from brake_env import presets
from brake_env.params import ModelParams
from brake_env.presets import (
    ADDED_AFTER_V0,
    CURRENT_VERSION,
    V0_PARAMS_HASH,
    VERSIONS,
    version_defaults,
    version_params,
)


def _snapshot() -> dict[str, Any]:
    text = resources.files("brake_env.presets").joinpath("v0.json").read_text(encoding="utf-8")
    return json.loads(text)


def _flat(record: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"group.field": value}`` of a nested JSON-style record (values as JSON gives them)."""
    out: dict[str, Any] = {}
    for name, value in record.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{name}."))
        else:
            out[f"{prefix}{name}"] = json.loads(json.dumps(value))
    return out


def test_the_v0_snapshot_is_the_record_of_hash_e4639343ee9465c2():
    """The shipped file holds the record of that hash (ModelParams.hash's canonical JSON)."""
    canonical = json.dumps(_snapshot(), sort_keys=True, separators=(",", ":"))
    assert hashlib.sha256(canonical.encode()).hexdigest()[:16] == V0_PARAMS_HASH
    assert V0_PARAMS_HASH == "e4639343ee9465c2"


def test_v0_is_the_snapshot_plus_exactly_the_fields_added_after_it():
    """Every value of the snapshot is v0's; every field that the records gained since is in
    ADDED_AFTER_V0 with the value v0 takes (a field missing there would take its new default
    in v0), and ADDED_AFTER_V0 names no field of the snapshot (that would change v0)."""
    snapshot = _flat(_snapshot())
    v0 = _flat(version_defaults("v0").to_dict())
    assert {k: v0.get(k) for k in snapshot} == snapshot
    added = {k: v for k, v in v0.items() if k not in snapshot}
    assert added == _flat(ADDED_AFTER_V0)


def test_added_fields_are_merged_into_the_snapshot_group_by_group(monkeypatch):
    """ADDED_AFTER_V0 sets the fields it names and keeps the snapshot's others, a segment of
    ``body`` included (two snapshot fields stand in for added ones here)."""
    monkeypatch.setitem(ADDED_AFTER_V0, "contacts", {"friction": 0.5})
    monkeypatch.setitem(ADDED_AFTER_V0, "body", {"hat": {"mass": 50.0}})
    snapshot = _snapshot()
    v0 = version_defaults("v0")
    assert v0.contacts.friction == 0.5 and v0.body.hat.mass == 50.0
    assert v0.contacts.friction_velocity == snapshot["contacts"]["friction_velocity"]
    assert v0.body.hat.length == snapshot["body"]["hat"]["length"]
    assert v0.body.thigh.mass == snapshot["body"]["thigh"]["mass"]


def test_v1_is_the_current_defaults():
    assert version_defaults("v1") == ModelParams()
    assert CURRENT_VERSION == VERSIONS[-1] == "v1"
    assert VERSIONS == ("v0", "v1")


@pytest.mark.parametrize("name", ["v2", "V0", "", None])
def test_an_unknown_preset_is_refused_naming_the_known_ones(name):
    with pytest.raises(ValueError, match=r"unknown parameter preset .*the presets are 'v0', 'v1'"):
        version_defaults(name)
    with pytest.raises(ValueError, match="unknown parameter preset"):
        version_params(name, ModelParams())


@pytest.fixture
def distinct_v0(monkeypatch):
    """A v0 snapshot whose friction (0.7) differs from the current defaults', so that a
    version's values can be told from the other's while v0 and v1 still agree."""
    record = _snapshot()
    record["contacts"]["friction"] = 0.7
    monkeypatch.setattr(presets, "_snapshot", lambda name: json.dumps(record))
    assert ModelParams().contacts.friction != 0.7


def test_a_dict_of_groups_applies_on_top_of_the_versions_defaults(distinct_v0):
    override = {"contacts": {"friction_velocity": 0.3}, "muscles": {"damping": 0.002}}
    v0 = version_params("v0", override)
    assert (v0.contacts.friction_velocity, v0.muscles.damping) == (0.3, 0.002)
    assert v0.contacts.friction == 0.7
    assert v0 == version_defaults("v0").replace(**override)
    assert version_params("v1", override) == ModelParams().replace(**override)


def test_a_complete_record_is_taken_as_it_is_and_none_gives_the_defaults(distinct_v0):
    mine = ModelParams().replace(contacts={"friction": 0.9})
    assert version_params("v0", mine) is mine
    assert version_params("v0").contacts.friction == 0.7
    assert version_params("v1") == ModelParams()


def test_bad_params_are_refused():
    with pytest.raises(TypeError, match="params must be a ModelParams or a dict"):
        version_params("v0", [("contacts", {})])
    with pytest.raises(ValueError, match=r"has no parameter\(s\) \['contact'\]"):
        version_params("v0", {"contact": {"friction": 0.8}})
    with pytest.raises(ValueError, match=r"has no parameter\(s\) \['fricton'\]"):
        version_params("v1", {"contacts": {"fricton": 0.8}})
