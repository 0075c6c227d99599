"""The action mapping: one action (the single environments' scalar path) and a batch (the
vector environments' ufunc path) give the same stimulations, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from brake_env.envs.actions import to_stimulation

EDGES = [-1.0, 1.0, -0.0, 0.0, -1.5, 2.0, 1e308, -1e308, np.nextafter(1.0, 2.0),
         np.nextafter(-1.0, -2.0), 0.3, -0.7]


def batches() -> list[np.ndarray]:
    rng = np.random.default_rng(3)
    out = [rng.uniform(-1.2, 1.2, (200, 6)).astype(dtype) for dtype in
           (np.float32, np.float64, np.float16)]
    edges = np.array(EDGES)
    out.append(np.stack([np.roll(edges, k)[:6] for k in range(len(edges))]))
    out.append(rng.integers(-2, 3, (50, 6)))
    return out


@pytest.mark.parametrize("raw", [False, True])
def test_one_action_maps_as_the_batch_does(raw):
    for batch in batches():
        expected = to_stimulation(batch, raw, (len(batch),))
        for action, row in zip(batch, expected, strict=True):
            got = to_stimulation(action, raw)
            assert got.dtype == np.float64 and got.shape == (6,)
            assert np.array_equal(got, row), (action, got, row)
            assert got.min() >= 0.0 and got.max() <= 1.0
    # -0.0 in the raw box is the stimulation 0, not a negative zero.
    assert not np.signbit(to_stimulation(np.full(6, -0.0), True)).any()


def test_hand_values():
    action = np.array([-1.0, 1.0, 0.0, 0.5, -3.0, 7.0], dtype=np.float32)
    assert to_stimulation(action, False).tolist() == [0.0, 1.0, 0.5, 0.75, 0.0, 1.0]
    assert to_stimulation(action, True).tolist() == [0.0, 1.0, 0.0, 0.5, 0.0, 1.0]
    assert to_stimulation([0, 1, 0, 1, 0, 1], True).tolist() == [0.0, 1.0] * 3


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("batch_shape", [(), (2,)])
def test_non_finite_actions_are_refused_by_both_paths(bad, batch_shape):
    action = np.zeros((*batch_shape, 6))
    action[..., 4] = bad
    with pytest.raises(ValueError, match="action must be finite"):
        to_stimulation(action, False, batch_shape)


@pytest.mark.parametrize("action", [np.zeros(5), np.zeros((1, 6)), "0.1", [True] * 6,
                                    np.zeros(6, dtype=complex), None])
def test_malformed_single_actions_are_refused(action):
    with pytest.raises(ValueError, match="action must"):
        to_stimulation(action, False)
