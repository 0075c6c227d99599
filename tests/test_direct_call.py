"""DirectCall: the compiled code without numba's dispatch, only while that is safe."""

from __future__ import annotations

import pickle
from typing import NamedTuple

import gymnasium as gym
import numpy as np
import pytest
from numba import njit

import brake_env  # noqa: F401  (registers the environments)
from brake_env._jit import DirectCall


class Record(NamedTuple):
    values: np.ndarray
    scale: float


@njit
def _scaled_sum(rows, record, out):
    for r in rows:
        out[r] = record.values[r] * record.scale
    return rows.shape[0]


def _counting(dispatcher):
    """A DirectCall whose dispatcher calls are counted."""
    call = DirectCall(dispatcher)
    count = {"dispatched": 0}
    original = call.dispatcher

    class Counting:
        overloads = original.overloads

        @staticmethod
        def typeof_pyval(value):
            return original.typeof_pyval(value)

        def __call__(self, *args):
            count["dispatched"] += 1
            return original(*args)

    call.dispatcher = Counting()
    return call, count


def test_same_objects_skip_the_dispatcher_and_give_the_same_result():
    call, count = _counting(_scaled_sum)
    record = Record(np.arange(5.0), 2.0)
    out = np.zeros(5)
    rows = np.array([0, 3], dtype=np.int64)
    assert call(rows, record, out) == 2
    assert count["dispatched"] == 1
    out[:] = 0.0
    assert call(np.array([1, 4], dtype=np.int64), record, out) == 2     # new rows, same type
    assert count["dispatched"] == 1
    assert out.tolist() == [0.0, 2.0, 0.0, 0.0, 8.0]


def test_a_new_object_or_another_row_type_goes_through_the_dispatcher():
    call, count = _counting(_scaled_sum)
    record = Record(np.arange(5.0), 2.0)
    out = np.zeros(5)
    rows = np.array([0], dtype=np.int64)
    call(rows, record, out)
    other = Record(np.arange(5.0) + 10.0, 3.0)          # same type, other object
    call(rows, other, out)
    assert count["dispatched"] == 2 and out[0] == 30.0
    call(np.array([0], dtype=np.int32), other, out)       # another type of rows
    assert count["dispatched"] == 3
    call(np.arange(4, dtype=np.int64)[::2], other, out)   # not contiguous: another layout
    assert count["dispatched"] == 4 and out[2] == 36.0
    call(np.arange(4, dtype=np.int64)[::2], other, out)
    assert count["dispatched"] == 4
    call(np.arange(4, dtype=np.int64)[::2], other, np.zeros(5))    # a new array, same type
    assert count["dispatched"] == 4
    call(np.arange(4, dtype=np.int64)[::2], other, np.zeros(5, dtype=np.float32))
    assert count["dispatched"] == 5


def test_pickling_drops_the_reference():
    call = DirectCall(_scaled_sum)
    call(np.array([0], dtype=np.int64), Record(np.arange(2.0), 1.0), np.zeros(2))
    copy = pickle.loads(pickle.dumps(call))
    assert copy._reference is None and copy.dispatcher is _scaled_sum


@pytest.mark.parametrize("replace_protocol", [False, True])
def test_crash_env_steps_equal_with_and_without_direct_calls(replace_protocol):
    """Bit for bit the same episode as through numba's dispatcher; replacing a record the step
    reads (as a user may) takes effect at once."""
    def run(direct: bool):
        env = gym.make("BrakeCrash-v0").unwrapped
        if not direct:
            env.core._step_rows = env.core._step_rows.dispatcher
        env.reset(seed=3)
        rng = np.random.default_rng(3)
        out = []
        for k in range(60):
            if replace_protocol and k == 20:
                p = env.core.protocol
                env.core.protocol = p._replace(braking=p.braking._replace(max_step=1e-3))
            obs, reward, term, _, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
            out.append((obs.tobytes(), reward, info["pedal_force"]))
            if term:
                break
        return out

    assert run(True) == run(False)


def test_vector_env_steps_stay_on_the_direct_path():
    """New action arrays every step and new row subsets on every thread: dispatched only in the
    first call (once by each thread that got there before the reference existed)."""
    venv = gym.make_vec("BrakeCrash-v0", num_envs=6, vectorization_mode="vector_entry_point",
                        num_threads=2)
    core = venv.unwrapped.core
    core._step_rows, count = _counting(core._step_rows.dispatcher)
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        venv.step(rng.uniform(-1, 1, (6, 6)).astype(np.float32))
    venv.close()
    assert count["dispatched"] <= 2
