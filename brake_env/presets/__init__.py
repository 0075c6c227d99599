"""Parameter presets of the environment versions: the model defaults that each id runs on.

By Gymnasium's versioning convention an environment's numbers never change under an id, so a
change of the model's defaults gets a new version: ``BrakePosture-v0`` and ``BrakeCrash-v0`` run
on brake-env's defaults of parameter hash ``e4639343ee9465c2`` (preset ``v0``: the snapshot
``v0.json``, ``ModelParams().to_dict()`` of that code), ``-v1`` on the defaults of
:class:`~brake_env.params.ModelParams` (preset ``v1``).

A field added to the parameter records after a snapshot is missing from it, and
``ModelParams.from_dict`` would fill it from the *new* defaults; :data:`ADDED_AFTER_V0` holds,
for each such field, the value that reproduces v0 (``tests/test_presets.py`` fails while a
field is missing from both).  A changed default of an existing field needs nothing (the
snapshot holds v0's value); a renamed or removed field makes the snapshot fail to load, loudly
(``from_dict`` rejects unknown names).

>>> version_params("v0", {"contacts": {"friction": 0.8}}).contacts.friction
0.8
"""

from __future__ import annotations

import functools
import json
from collections.abc import Mapping
from importlib import resources
from typing import Any

from brake_env.params import ModelParams

VERSIONS = ("v0", "v1")
"""The parameter presets, one per environment version."""
CURRENT_VERSION = "v1"
"""The version whose defaults are ``ModelParams()``: the default of the environment classes
when they are constructed without an id."""
V0_PARAMS_HASH = "e4639343ee9465c2"
"""``ModelParams.hash`` of the ``v0.json`` snapshot (``version_defaults("v0")`` has the fields of
:data:`ADDED_AFTER_V0` besides, so its hash differs; its behaviour does not)."""

ADDED_AFTER_V0: dict[str, dict[str, Any]] = {
    "contacts": {
        # the progressive seat and foot terms (issue 24): 0 = off, v0's laws
        "foot_law_range": 0.010, "foot_material_depth": 0.020, "foot_bottomed_stiffness": 0.0,
        "foot_bottoming_damping": 1.0, "seat_material_depth": 0.095,
        "seat_densified_ratio": 0.0, "seat_densification_damping": 1.0,
        # the toepan is the pedal
        "pedal_pad": False,
    },
    "cabin": {"pedal_along": 0.15, "pedal_standoff": 0.02, "pedal_pad_length": 0.07},
}
"""Fields added to the parameter records after the ``v0.json`` snapshot: group -> field -> the
value that reproduces v0's behaviour (a segment of ``body`` nests one level more).  Applied on
top of the snapshot: a field left out would take its new default in v0.  The values of fields
that act only through a switch that is off here (a depth beside a stiffness of 0) are pinned
too, so that v0's record, and its hash, never move with the defaults."""


@functools.cache
def _snapshot(name: str) -> str:
    """The JSON text of a shipped snapshot (package data, found in a wheel as in a checkout)."""
    return resources.files(__package__).joinpath(f"{name}.json").read_text(encoding="utf-8")


def _merged(record: dict[str, Any], fields: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of the JSON-style ``record`` with ``fields`` put in; a group given as a mapping is
    merged into the record's group (its other fields kept)."""
    out = dict(record)
    for name, value in fields.items():
        if isinstance(value, Mapping) and isinstance(out.get(name), dict):
            out[name] = _merged(out[name], value)
        else:
            out[name] = value
    return out


def version_defaults(name: str) -> ModelParams:
    """The default parameters of environment version ``name`` (one of :data:`VERSIONS`):
    ``"v0"`` the snapshot of brake-env's defaults of hash ``e4639343ee9465c2`` with
    :data:`ADDED_AFTER_V0`, ``"v1"`` ``ModelParams()``; ValueError for another name."""
    if name == "v1":
        return ModelParams()
    if name == "v0":
        # One build from the merged record: the snapshot with the new defaults of added fields
        # is never validated on its own.
        return ModelParams.from_dict(_merged(json.loads(_snapshot("v0")), ADDED_AFTER_V0))
    raise ValueError(f"unknown parameter preset {name!r}; the presets are "
                     f"{', '.join(repr(v) for v in VERSIONS)}")


def version_params(version: str, params: ModelParams | Mapping[str, Any] | None = None
                   ) -> ModelParams:
    """The parameter record that an environment of ``version`` runs on.

    ``params`` None: the version's defaults.  A mapping of groups to fields (as
    :meth:`ModelParams.replace` takes them, e.g. ``{"contacts": {"friction": 0.8}}``): those
    values on top of the version's defaults, every other value the version's.  A
    :class:`ModelParams`: that record as it is, whichever the version (a complete record leaves
    nothing to choose; start it from ``version_defaults(version)`` to keep the version's
    values).  ``version`` is checked in every case."""
    defaults = version_defaults(version)
    if params is None:
        return defaults
    if isinstance(params, ModelParams):
        return params
    if isinstance(params, Mapping):
        return defaults.replace(**params)
    raise TypeError("params must be a ModelParams or a dict of parameter groups, got "
                    f"{type(params).__name__}")


__all__ = ["ADDED_AFTER_V0", "CURRENT_VERSION", "V0_PARAMS_HASH", "VERSIONS", "version_defaults",
           "version_params"]
