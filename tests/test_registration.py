"""``import brake_env`` registers the environments by entry-point strings and stays light.

The import checks run in fresh interpreters: this test process has long imported everything.
"""

from __future__ import annotations

import json
import subprocess
import sys
import warnings

import gymnasium as gym
import pytest

import brake_env  # noqa: F401  (registers the environments)
from brake_env import presets
from brake_env.params import ModelParams
from brake_env.presets import version_defaults, version_params
from brake_env.registration import ENV_IDS, ENV_VERSIONS, register_envs

# What `import brake_env` must leave unimported: the environment package (its modules import the
# batch kernels, vector envs and rendering), the plotting, CLI and study layers, and the heavy
# third-party packages only those layers use. Numba, scipy and pandas (the simulator) are fine,
# and so is gymnasium, which the registration itself needs.
FORBIDDEN = ("brake_env.envs", "brake_env.plotting", "brake_env.cli", "agents", "matplotlib",
             "statsmodels", "torch", "stable_baselines3", "tensorboard", "dask")


def _run(code: str) -> dict:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.splitlines()[-1])


def test_import_is_light_and_registers_both_ids():
    found = _run(
        "import json, sys\n"
        "import brake_env, gymnasium\n"
        f"forbidden = {FORBIDDEN!r}\n"
        "loaded = sorted(m for m in sys.modules\n"
        "                if any(m == f or m.startswith(f + '.') for f in forbidden))\n"
        "ids = [i for i in gymnasium.registry if i.startswith('Brake')]\n"
        "print(json.dumps({'loaded': loaded, 'ids': ids}))\n"
    )
    assert found["loaded"] == []
    assert set(ENV_IDS) <= set(found["ids"])


def test_envs_attribute_imports_the_environment_package():
    found = _run(
        "import json, sys\n"
        "import brake_env\n"
        "name = brake_env.envs.BrakeCrashEnv.__name__\n"
        "print(json.dumps({'name': name, 'loaded': 'brake_env.envs.crash' in sys.modules}))\n"
    )
    assert found == {"name": "BrakeCrashEnv", "loaded": True}


def test_make_and_make_vec_after_only_import_brake_env():
    found = _run(
        "import json\n"
        "import brake_env\n"
        "import gymnasium as gym\n"
        "env = gym.make('BrakeCrash-v0')\n"
        "name = type(env.unwrapped).__name__\n"
        "env.close()\n"
        "vec = {}\n"
        f"for env_id in {ENV_IDS!r}:\n"
        "    v = gym.make_vec(env_id, num_envs=2, vectorization_mode='vector_entry_point')\n"
        "    vec[env_id] = [type(v).__module__, type(v).__name__, v.num_envs, v.version]\n"
        "    v.close()\n"
        "print(json.dumps({'env': name, 'vec': vec}))\n"
    )
    assert found["env"] == "BrakeCrashEnv"
    assert found["vec"] == {
        "BrakePosture-v0": ["brake_env.envs.vector", "BrakePostureVectorEnv", 2, "v0"],
        "BrakeCrash-v0": ["brake_env.envs.vector", "BrakeCrashVectorEnv", 2, "v0"],
        "BrakePosture-v1": ["brake_env.envs.vector", "BrakePostureVectorEnv", 2, "v1"],
        "BrakeCrash-v1": ["brake_env.envs.vector", "BrakeCrashVectorEnv", 2, "v1"],
    }


def test_registration_is_idempotent():
    specs = {env_id: gym.registry[env_id] for env_id in ENV_IDS}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium warns when an id is overridden
        register_envs()
        register_envs()
    assert all(gym.registry[env_id] is spec for env_id, spec in specs.items())
    assert specs["BrakeCrash-v0"].entry_point == "brake_env.envs.crash:BrakeCrashEnv"
    assert specs["BrakePosture-v0"].vector_entry_point == (
        "brake_env.envs.vector:BrakePostureVectorEnv")
    assert specs["BrakeCrash-v1"].entry_point == specs["BrakeCrash-v0"].entry_point


def test_both_versions_of_both_environments_are_registered_with_their_preset():
    assert ENV_IDS == ("BrakePosture-v0", "BrakeCrash-v0", "BrakePosture-v1", "BrakeCrash-v1")
    for env_id, version in ENV_VERSIONS.items():
        assert env_id.endswith(f"-{version}")
        assert gym.spec(env_id).kwargs == {"version": version}


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_an_id_runs_on_its_versions_defaults_single_and_vector(env_id):
    """``gym.make`` and both ``gym.make_vec`` modes build the environment of the id's version on
    that version's parameters (v0: the preset of hash e4639343ee9465c2)."""
    version = ENV_VERSIONS[env_id]
    expected = version_defaults(version).hash
    env = gym.make(env_id).unwrapped
    assert (env.version, env.params.hash) == (version, expected)
    env.close()
    for mode in ("vector_entry_point", "sync"):
        venv = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode)
        subs = [venv] if mode == "vector_entry_point" else [e.unwrapped for e in venv.envs]
        for sub in subs:
            params = sub.core.scenario.params if mode == "vector_entry_point" else sub.params
            assert (sub.version, params.hash) == (version, expected)
        venv.close()


def test_a_partial_override_keeps_the_other_values_of_the_ids_version(monkeypatch):
    """With a v0 whose friction differs from the current defaults', ``params={group: {...}}``
    on a v0 id changes the values it names and keeps v0's friction, single and vector; a
    ``ModelParams`` is taken as it is."""
    record = json.loads(presets._snapshot("v0"))
    record["contacts"]["friction"] = 0.7
    monkeypatch.setattr(presets, "_snapshot", lambda name: json.dumps(record))
    assert ModelParams().contacts.friction != 0.7
    override = {"integrator": {"max_step": 4e-3}}
    env = gym.make("BrakePosture-v0", params=override).unwrapped
    assert env.params == version_params("v0", override)
    assert (env.params.contacts.friction, env.params.integrator.max_step) == (0.7, 4e-3)
    env.close()
    venv = gym.make_vec("BrakePosture-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        params=override)
    assert venv.core.scenario.params == env.params
    venv.close()
    env = gym.make("BrakePosture-v1", params=override).unwrapped
    assert env.params == ModelParams().replace(**override)
    assert env.params.contacts.friction != 0.7
    env.close()
    mine = version_defaults("v1").replace(**override)
    env = gym.make("BrakePosture-v0", params=mine).unwrapped
    assert env.params is mine
    env.close()


def test_an_unknown_version_is_refused_by_the_environments():
    with pytest.raises(ValueError, match=r"unknown parameter preset 'v7'.*'v0', 'v1'"):
        gym.make("BrakeCrash-v0", version="v7")
    with pytest.raises(ValueError, match=r"unknown parameter preset 'v7'"):
        gym.make_vec("BrakePosture-v1", num_envs=2, vectorization_mode="vector_entry_point",
                     version="v7")
