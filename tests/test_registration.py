"""``import brake_env`` registers the environments by entry-point strings and stays light.

The import checks run in fresh interpreters: this test process has long imported everything.
"""

from __future__ import annotations

import json
import subprocess
import sys
import warnings

import gymnasium as gym

import brake_env  # noqa: F401  (registers the environments)
from brake_env.registration import ENV_IDS, register_envs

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
        "    vec[env_id] = [type(v).__module__, type(v).__name__, v.num_envs]\n"
        "    v.close()\n"
        "print(json.dumps({'env': name, 'vec': vec}))\n"
    )
    assert found["env"] == "BrakeCrashEnv"
    assert found["vec"] == {
        "BrakePosture-v0": ["brake_env.envs.vector", "BrakePostureVectorEnv", 2],
        "BrakeCrash-v0": ["brake_env.envs.vector", "BrakeCrashVectorEnv", 2],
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
