"""BrakeCrash-v0: closed-loop muscle control of a braking driver through a frontal crash."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from brake_env.envs import _common
from brake_env.envs._common import (
    DEFAULT_DELTA_V_RANGE,
    DEFAULT_PULSE_DURATION_RANGE,
    DEFAULT_TARGET_PEDAL_FORCE,
    DEFAULT_TARGET_PEDAL_FORCE_RANGE,
    Scenario,
    ThreadRunner,
)
from brake_env.model.pulse import CrashPulse
from brake_env.params import MUSCLE_NAMES, ModelParams
from brake_env.simulator import batch
from brake_env.simulator.batch import (
    I_DONE,
    I_IMPACTED,
    I_K,
    I_STATUS,
    N_OBS_RAW,
    N_TERMS,
    S_BELT,
    S_DIAG,
    S_DIAG_IMPACT,
    S_H,
    S_HIST,
    S_PEAK,
    S_PEAK_T,
    S_REPORTED,
    S_T_END,
    S_T_IMPACT,
    S_TARGET,
    S_U,
    S_Y,
    S_Y_IMPACT,
    TERM_NAMES,
)
from brake_env.simulator.derivative import (
    D_ACCEL,
    D_BF,
    D_HAT_HEIGHT,
    D_HD,
    N_DIAG,
    N_MUSCLES,
    N_STATE,
    evaluate,
)
from brake_env.simulator.integrator import N_PEAKS, PEAK_NAMES, STATUS_MESSAGES
from brake_env.simulator.trial import pre_impact_variables

DEFAULT_CONTROL_FREQUENCY = 100.0
"""Control steps per second (Hz)."""
DEFAULT_NEURAL_DELAY = 0.030
"""Delay (s) between an action and its arrival at the muscles."""
DEFAULT_TIME_TO_IMPACT_RANGE = (0.5, 1.5)
"""Range (s after braking onset) of the uniformly drawn impact time."""
MAX_TIME_TO_IMPACT = 5.0
"""Latest accepted impact time (s after braking onset)."""
DEFAULT_RENDER_CRASH_SUBSTEPS = 10
"""Frames per control step during the crash with ``render_mode="rgb_array_list"``."""

DEFAULT_CRASH_WEIGHTS = {
    "tracking": 5.0,
    "calcaneal": 1.0,
    "ankle": 1.0,
    "effort": 0.1,
    "braking": 10.0,
    "posture": 5.0,
}
DEFAULT_UNSTABLE_PENALTY = 100.0

# (name, unit, offset, multiplier, low, high) of the raw observation entries: obs = clip((raw -
# offset) * multiplier, low, high).
_COORD = ("x_hip", "y_hip", "theta_hat", "theta_hip_r", "theta_knee_r", "theta_ankle_r",
          "theta_hip_l", "theta_knee_l", "theta_ankle_l")


def observation_table(params: ModelParams) -> list[tuple[str, str, float, float, float, float]]:
    """Rows (name, unit, offset, multiplier, low, high) of the raw observation (36 entries)."""
    rows: list[tuple[str, str, float, float, float, float]] = [
        ("x_hip", "m", -0.8, 10.0, -10.0, 10.0),
        ("y_hip", "m", 0.25, 10.0, -10.0, 10.0),
    ]
    for name in _COORD[2:]:
        rows.append((name, "rad", 0.0, 1.0, -5.0, 5.0))
    rows.append(("v_x_hip", "m/s", 0.0, 0.1, -10.0, 10.0))
    rows.append(("v_y_hip", "m/s", 0.0, 0.1, -10.0, 10.0))
    for name in _COORD[2:]:
        rows.append(("omega_" + name[6:], "rad/s", 0.0, 0.1, -10.0, 10.0))
    for m in MUSCLE_NAMES:
        rows.append((f"activation_{m}", "1", 0.0, 1.0, 0.0, 1.0))
    for m, fmax in zip(MUSCLE_NAMES, params.muscles.max_force, strict=True):
        rows.append((f"force_{m}", "N", 0.0, 1.0 / fmax, 0.0, 10.0))
    rows += [
        ("pedal_force", "N", 0.0, 1e-3, 0.0, 20.0),
        ("heel_distance", "m", 0.0, 10.0, -5.0, 5.0),
        ("vehicle_acceleration", "m/s^2", 0.0, 0.01, -10.0, 10.0),
        ("time", "s", 0.0, 1.0, 0.0, 10.0),
        ("time_to_impact", "s", 0.0, 1.0, -1.0, 10.0),
        ("target_pedal_force", "N", 0.0, 1e-3, 0.0, 2.0),
    ]
    assert len(rows) == N_OBS_RAW
    return rows


def _weights(names: tuple[str, ...], values: dict[str, Any]) -> dict[str, float]:
    return {n: _common.check_weight(f"{n}_weight", values[n]) for n in names}


class CrashCore:
    """N independent BrakeCrash-v0 episodes as rows of the batch kernel's state matrices.

    Both :class:`BrakeCrashEnv` (N = 1) and :class:`~brake_env.envs.vector.BrakeCrashVectorEnv`
    drive one of these, so single and vector environments share every line of numerics.
    """

    def __init__(self, num_envs: int, params: ModelParams | None = None,
                 pulse: CrashPulse | None = None,
                 control_frequency: float = DEFAULT_CONTROL_FREQUENCY,
                 neural_delay: float = DEFAULT_NEURAL_DELAY,
                 time_to_impact_range: tuple[float, float] = DEFAULT_TIME_TO_IMPACT_RANGE,
                 target_pedal_force: float = DEFAULT_TARGET_PEDAL_FORCE,
                 randomize_context: bool = False,
                 target_pedal_force_range: tuple[float, float] = DEFAULT_TARGET_PEDAL_FORCE_RANGE,
                 delta_v_range: tuple[float, float] = DEFAULT_DELTA_V_RANGE,
                 pulse_duration_range: tuple[float, float] = DEFAULT_PULSE_DURATION_RANGE,
                 tracking_weight: float = DEFAULT_CRASH_WEIGHTS["tracking"],
                 calcaneal_weight: float = DEFAULT_CRASH_WEIGHTS["calcaneal"],
                 ankle_weight: float = DEFAULT_CRASH_WEIGHTS["ankle"],
                 effort_weight: float = DEFAULT_CRASH_WEIGHTS["effort"],
                 braking_weight: float = DEFAULT_CRASH_WEIGHTS["braking"],
                 posture_weight: float = DEFAULT_CRASH_WEIGHTS["posture"],
                 unstable_penalty: float = DEFAULT_UNSTABLE_PENALTY,
                 observe_time_to_impact: bool = True,
                 raw_stimulation: bool = False,
                 num_threads: int | None = None,
                 render_crash_substeps: int = DEFAULT_RENDER_CRASH_SUBSTEPS,
                 record: bool = False):
        if int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.n = int(num_envs)
        self.scenario = Scenario(params, pulse, target_pedal_force, randomize_context,
                                 target_pedal_force_range, delta_v_range, pulse_duration_range)
        sc = self.scenario
        p = sc.params
        self.control_frequency = _common.check_number("control_frequency", control_frequency,
                                                      0.0, 1e4, open_low=True)
        self.dt = 1.0 / self.control_frequency
        self.neural_delay = _common.check_number("neural_delay", neural_delay, 0.0, 1.0)
        self.time_to_impact_range = _common.check_range(
            "time_to_impact_range", time_to_impact_range, 0.0, MAX_TIME_TO_IMPACT)
        weights = _weights(("tracking", "calcaneal", "ankle", "effort", "braking", "posture"), {
            "tracking": tracking_weight, "calcaneal": calcaneal_weight, "ankle": ankle_weight,
            "effort": effort_weight, "braking": braking_weight, "posture": posture_weight})
        self.weights = weights
        self.unstable_penalty = _common.check_weight("unstable_penalty", unstable_penalty)
        self.observe_time_to_impact = bool(observe_time_to_impact)
        self.raw_stimulation = bool(raw_stimulation)
        self.render_crash_substeps = int(render_crash_substeps)
        if self.render_crash_substeps < 1:
            raise ValueError("render_crash_substeps must be >= 1")
        self.runner = ThreadRunner(num_threads)

        steps = math.floor(self.neural_delay / self.dt + 1e-9)
        rem = self.neural_delay - steps * self.dt
        if rem < 1e-12:
            rem = 0.0
        self.delay_steps = steps
        self.hist_len = steps + 2
        it = p.integrator
        C = _common.penalty_config(sc, weights)
        C[batch.C_T0] = p.protocol.seated_duration
        C[batch.C_DT] = self.dt
        C[batch.C_DELAY_STEPS] = steps
        C[batch.C_DELAY_REM] = rem
        C[batch.C_U_MIN] = sc.u_min
        C[batch.C_MAX_STEP] = it.max_step
        C[batch.C_MAX_STEP_CRASH] = it.max_step_crash
        C[batch.C_MIN_STEP] = it.min_step
        C[batch.C_MAX_STEPS] = it.max_steps
        C[batch.C_RTOL] = it.rtol
        C[batch.C_PULSE_DT] = sc.setup.pulse_dt
        C[batch.C_W_TRACK] = weights["tracking"]
        C[batch.C_W_EFFORT] = weights["effort"]
        C[batch.C_W_CF] = weights["calcaneal"]
        C[batch.C_W_AJ] = weights["ankle"]
        C[batch.C_UNSTABLE_PENALTY] = self.unstable_penalty
        C[batch.C_OBS_TTI] = 1.0 if self.observe_time_to_impact else 0.0
        C[batch.C_HIST_LEN] = self.hist_len
        C[batch.C_REC_DT] = self.dt / self.render_crash_substeps
        C[batch.C_BELT_SLACK] = p.belts.slack
        self.C = C
        self.model = sc.setup.model_tuple
        self.atol = sc.setup.atol
        table = observation_table(p)
        self.obs_table = table
        self.obs_offset = np.array([r[2] for r in table])
        self.obs_mul = np.array([r[3] for r in table])
        self.obs_low = np.array([r[4] for r in table])
        self.obs_high = np.array([r[5] for r in table])
        keep = [k for k in range(N_OBS_RAW)
                if self.observe_time_to_impact or k != batch.OBS_TTI]
        self.obs_names = tuple(table[k][0] for k in keep)
        self.observation_space = spaces.Box(self.obs_low[keep].astype(np.float32),
                                            self.obs_high[keep].astype(np.float32),
                                            dtype=np.float32)
        self.action_space = _common.action_space(self.raw_stimulation)
        self.n_obs = len(keep)

        self.seated = sc.setup.seated
        _, self.seated_diag, _ = evaluate(self.seated, np.full(N_MUSCLES, sc.u_min),
                                          model=sc.setup.model)
        self.width = batch.row_width(self.hist_len)
        n = self.n
        self.S = np.zeros((n, self.width))
        self.I = np.zeros((n, batch.I_COUNT), dtype=np.int64)
        self.I[:, I_DONE] = 1
        self.pulses = np.zeros((n, len(sc.setup.pulse)))
        self.plen = np.zeros(n, dtype=np.int64)
        self.obs = np.zeros((n, self.n_obs), dtype=np.float32)
        self.rew = np.zeros(n)
        self.terms = np.zeros((n, N_TERMS))
        self.ep_return = np.zeros(n)
        self.ep_len = np.zeros(n, dtype=np.int64)
        self.u_impact = np.zeros((n, N_MUSCLES))
        self.tti = np.zeros(n)
        self.contexts: list[_common.Context | None] = [None] * n
        self.record = bool(record)
        cap = self.render_crash_substeps + 4 if self.record else 0
        self.rec_t = np.zeros((n, cap))
        self.rec_y = np.zeros((n, cap, N_STATE))
        self.rec_diag = np.zeros((n, cap, N_DIAG))
        self.rec_n = np.zeros(n, dtype=np.int64)

    # ---- episodes ------------------------------------------------------------------------
    def reset_row(self, i: int, rng: np.random.Generator, options: dict[str, Any] | None
                  ) -> None:
        """Start a new episode in row i, drawing its scenario from ``rng`` (``options`` pins
        ``time_to_impact``, ``target_pedal_force``, ``delta_v``, ``pulse_duration``)."""
        options = dict(options or {})
        unknown = set(options) - {"time_to_impact", "target_pedal_force", "delta_v",
                                  "pulse_duration"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; BrakeCrash-v0 accepts "
                             "time_to_impact, target_pedal_force, delta_v and pulse_duration")
        tti = float(rng.uniform(*self.time_to_impact_range))
        ctx = self.scenario.draw(rng, options)
        if "time_to_impact" in options:
            tti = _common.check_number("options['time_to_impact']", options["time_to_impact"],
                                       0.0, MAX_TIME_TO_IMPACT)
        samples, duration = self.scenario.pulse_samples(ctx)
        if len(samples) > self.pulses.shape[1]:
            grown = np.zeros((self.n, len(samples)))
            grown[:, :self.pulses.shape[1]] = self.pulses
            self.pulses = grown
        self.pulses[i, :len(samples)] = samples
        self.pulses[i, len(samples):] = 0.0
        self.plen[i] = len(samples)
        p = self.scenario.params
        t0 = self.C[batch.C_T0]
        row = self.S[i]
        row[:] = 0.0
        row[S_Y:S_Y + N_STATE] = self.seated
        row[S_H] = p.integrator.max_step
        row[S_T_IMPACT] = t0 + tti
        row[S_T_END] = t0 + tti + duration + p.protocol.crash_margin
        row[S_PEAK:S_PEAK + N_PEAKS] = -np.inf
        row[S_TARGET] = ctx.target_pedal_force
        row[S_DIAG:S_DIAG + N_DIAG] = self.seated_diag
        row[S_U:S_U + N_MUSCLES] = self.scenario.u_min
        row[S_HIST:] = self.scenario.u_min
        self.I[i] = 0
        self.ep_return[i] = 0.0
        self.ep_len[i] = 0
        self.u_impact[i] = 0.0
        self.rec_n[i] = 0
        self.contexts[i] = _common.Context(ctx.target_pedal_force, ctx.delta_v if not ctx.custom
                                           else self.scenario.pulse.delta_v, duration,
                                           ctx.custom)
        self.tti[i] = tti

    def observe_rows(self, rows: np.ndarray) -> None:
        batch.crash_observe_rows(rows, self.S, self.I, self.C, self.obs_offset, self.obs_mul,
                                 self.obs_low, self.obs_high, self.obs)

    def step_rows(self, rows: np.ndarray, stimulation: np.ndarray) -> None:
        """Advance the given rows by one control interval (stimulation (N, 6) in [0, 1])."""
        was = self.I[rows, I_IMPACTED].copy()
        self.rec_n[rows] = 0
        self.runner.run(batch.crash_step_rows, rows, self.S, self.I, stimulation, self.C,
                        self.model, self.atol, self.pulses, self.plen, self.obs_offset,
                        self.obs_mul, self.obs_low, self.obs_high, self.obs, self.rew,
                        self.terms, self.rec_t, self.rec_y, self.rec_diag, self.rec_n)
        new = rows[(self.I[rows, I_IMPACTED] != 0) & (was == 0)]
        self.u_impact[new] = self.S[new, S_U:S_U + N_MUSCLES]
        self.ep_return[rows] += self.rew[rows]
        self.ep_len[rows] += 1

    # ---- information ---------------------------------------------------------------------
    def time_of(self, i: int) -> float:
        t = self.C[batch.C_T0] + self.I[i, I_K] * self.dt
        if self.I[i, I_DONE]:
            t = min(t, self.S[i, S_T_END])
        return t - self.C[batch.C_T0]

    def info_row(self, i: int, stepped: bool) -> dict[str, Any]:
        """The info dict of row i (reward terms only after a step)."""
        S, I = self.S[i], self.I[i]
        t = self.time_of(i)
        info: dict[str, Any] = {}
        if stepped:
            for k, name in enumerate(TERM_NAMES):
                info[f"reward_{name}"] = float(self.terms[i, k])
        impacted = bool(I[I_IMPACTED])
        info["time"] = t
        info["time_to_impact"] = float(self.tti[i]) - t
        info["impacted"] = impacted
        info["pedal_force"] = float(S[S_DIAG + D_BF])
        info["heel_distance"] = float(S[S_DIAG + D_HD])
        info["hat_com_height"] = float(S[S_DIAG + D_HAT_HEIGHT])
        info["vehicle_acceleration"] = float(S[S_DIAG + D_ACCEL])
        info["target_pedal_force"] = float(S[S_TARGET])
        info["stimulation"] = S[S_U:S_U + N_MUSCLES].copy()
        for k, name in enumerate(PEAK_NAMES):
            info[f"peak_{name}"] = float(S[S_PEAK + k]) if impacted else 0.0
        info["unstable"] = bool(I[I_STATUS] != 0)
        if impacted:
            pre = self.pre_impact(i)
            for name, value in pre.items():
                info[f"pre_impact_{name}"] = value
        if stepped and I[I_DONE]:
            info["summary"] = self.summary(i)
        return info

    def pre_impact(self, i: int) -> dict[str, Any]:
        S = self.S[i]
        return pre_impact_variables(S[S_DIAG_IMPACT:S_DIAG_IMPACT + N_DIAG],
                                    S[S_Y_IMPACT:S_Y_IMPACT + N_STATE],
                                    self.scenario.params.protocol)

    def summary(self, i: int) -> dict[str, Any]:
        S, I = self.S[i], self.I[i]
        impacted = bool(I[I_IMPACTED])
        unstable = bool(I[I_STATUS] != 0)
        pre = self.pre_impact(i) if impacted else None
        crashed = impacted and not unstable
        status = "ok"
        if unstable:
            phase = "crash" if impacted else "braking"
            status = f"{phase}: {STATUS_MESSAGES[int(I[I_STATUS])]}"
        ctx = self.contexts[i]
        extra = {
            "episode_return": float(self.ep_return[i]),
            "episode_length": int(self.ep_len[i]),
            "time_to_impact": float(self.tti[i]),
            "target_pedal_force": float(S[S_TARGET]),
            "delta_v": float(ctx.delta_v) if ctx else math.nan,
            "pulse_duration": float(ctx.pulse_duration) if ctx else math.nan,
            "belt_rest_lap": float(S[S_BELT]),
            "belt_rest_shoulder": float(S[S_BELT + 1]),
            "crash_return": -float(self.weights["calcaneal"] * S[S_REPORTED]
                                   + self.weights["ankle"] * S[S_REPORTED + 1])
            / self.scenario.body_weight,
        }
        return _common.summary(self.u_impact[i], pre,
                               S[S_PEAK:S_PEAK + N_PEAKS] if crashed else None,
                               S[S_PEAK_T:S_PEAK_T + N_PEAKS] if crashed else None,
                               unstable, status, extra)

    def frames_of_last_step(self, i: int) -> list[tuple[float, np.ndarray, np.ndarray, bool]]:
        """Snapshots (time since onset, q, diag, impacted) of the last step for rendering:
        the final state before impact, every recorded sub-state once the crash has begun."""
        n = int(self.rec_n[i])
        t0 = self.C[batch.C_T0]
        impacted = bool(self.I[i, I_IMPACTED])
        t_imp = self.S[i, S_T_IMPACT]
        out = []
        if impacted and n:
            t_start = t0 + (self.I[i, I_K] - 1) * self.dt
            for k in range(n):
                t = self.rec_t[i, k]
                if t > t_start + 1e-12 and (t >= t_imp or k == n - 1):
                    out.append((t - t0, self.rec_y[i, k, :9].copy(), self.rec_diag[i, k].copy(),
                                t >= t_imp))
            if out:
                return out
        return [(self.time_of(i), self.S[i, S_Y:S_Y + 9].copy(),
                 self.S[i, S_DIAG:S_DIAG + N_DIAG].copy(), impacted)]

    def close(self) -> None:
        self.runner.close()


class BrakeCrashEnv(_common.RenderedEnvMixin, gym.Env):
    r"""
    ## Description
    Closed-loop control of the six right-leg muscles of a driver who brakes and is then hit by
    a frontal crash: the 2D, 9-DOF forward-dynamics musculoskeletal model of Hardin, Su & van
    den Bogert (J Biomech Eng 2004) with Hill-type muscles, 104 foot/thigh/back contact
    elements with friction, lap and shoulder belts and a crash pulse (`SPEC.md`).

    An episode starts at braking onset, from the relaxed seated posture after 2 s (cached), and
    runs at `control_frequency` (default 100 Hz).  At a random time (default uniform 0.5-1.5 s
    after onset) the crash begins: the vehicle decelerates with the crash pulse (default half
    sine, 61.5 km/h in 100 ms, about 27 g), the belt retractors lock and the integrator switches
    to its crash step.  The agent must press the brake pedal with the target force until then and
    arrange its leg so that the peak calcaneal force $F_{CF}$ and ankle joint force $F_{AJ}$
    during the crash stay low.  Actions reach the muscles after a neural delay (default 30 ms).

    ## Action Space
    `Box(-1, 1, (6,), float32)`: the neural stimulation of each muscle, mapped to
    $u = (a + 1) / 2 \in [0, 1]$ (with `raw_stimulation=True` the box is `Box(0, 1, (6,))` and
    $u = a$).  Finite values outside the box are clipped; NaN, inf or a wrong shape raise
    `ValueError`.  The stimulation applied at time $t$ is the one commanded at $t - $
    `neural_delay` (before that, the relaxed floor of 0.005); within a control interval it
    switches as a step at the delayed time.

    | Num | Action | Control Min | Control Max | Muscle | Unit |
    | --- | --- | --- | --- | --- | --- |
    | 0 | stimulation of the glutei | -1 | 1 | glutei | 1 (u in [0, 1]) |
    | 1 | stimulation of the hamstrings | -1 | 1 | hamstrings | 1 (u in [0, 1]) |
    | 2 | stimulation of rectus femoris | -1 | 1 | rectus_femoris | 1 (u in [0, 1]) |
    | 3 | stimulation of the vasti | -1 | 1 | vasti | 1 (u in [0, 1]) |
    | 4 | stimulation of gastrocnemius | -1 | 1 | gastrocnemius | 1 (u in [0, 1]) |
    | 5 | stimulation of the soleus | -1 | 1 | soleus | 1 (u in [0, 1]) |

    ## Observation Space
    `Box(low, high, (36,), float32)` (35 with `observe_time_to_impact=False`, which drops entry
    34).  Every entry is scaled to O(1): obs = clip((value - offset) x multiplier, Min, Max);
    Min/Max below are in scaled units, the physical range is offset + [Min, Max] / multiplier.
    Angles follow SPEC section 0 (relative, counter-clockwise positive; right leg = "_r").

    | Num | Observation | Unit | Offset | Multiplier | Min | Max |
    | --- | --- | --- | --- | --- | --- | --- |
    | 0 | hip joint x (vehicle frame) | m | -0.8 | 10 | -10 | 10 |
    | 1 | hip joint y | m | 0.25 | 10 | -10 | 10 |
    | 2 | HAT angle | rad | 0 | 1 | -5 | 5 |
    | 3-5 | right hip, knee, ankle angle | rad | 0 | 1 | -5 | 5 |
    | 6-8 | left hip, knee, ankle angle | rad | 0 | 1 | -5 | 5 |
    | 9-10 | hip joint velocity x, y | m/s | 0 | 0.1 | -10 | 10 |
    | 11-17 | angular velocities of entries 2-8 | rad/s | 0 | 0.1 | -10 | 10 |
    | 18-23 | activations (muscle order of the actions) | 1 | 0 | 1 | 0 | 1 |
    | 24-29 | muscle (SEE) forces | N | 0 | 1 / Fmax | 0 | 10 |
    | 30 | brake pedal force (toepan on the right foot) | N | 0 | 1e-3 | 0 | 20 |
    | 31 | heel distance to the toepan | m | 0 | 10 | -5 | 5 |
    | 32 | vehicle acceleration (negative in the crash) | m/s^2 | 0 | 0.01 | -10 | 10 |
    | 33 | time since braking onset | s | 0 | 1 | 0 | 10 |
    | 34 | time to impact (negative after impact) | s | 0 | 1 | -1 | 10 |
    | 35 | target pedal force | N | 0 | 1e-3 | 0 | 2 |

    Fmax: 1705, 1770, 663, 7403, 1639, 3883 N (SPEC Table 1).  `env.unwrapped.observation_names`
    lists the entries; `observation_table(params)` gives the numbers.

    ## Rewards
    Per step, with $BW$ the body weight (751 N), $F^*$ the target pedal force, $BF$ the pedal
    force at the end of the pre-impact part $\Delta t_{pre}$ of the step and $u$ the commanded
    stimulation:

    ***reward*** *=* *tracking + crash + effort + braking + posture + unstable*

    - *tracking* $= -w_{track}\,\Delta t_{pre}\,|BF - F^*| / BW$ (before impact; the episode
      sum is the time integral of the relative tracking error), $w_{track}$ = `tracking_weight`
      = 5 per second.
    - *crash* $= -(w_{CF}\,\Delta\hat F_{CF} + w_{AJ}\,\Delta\hat F_{AJ}) / BW$, the increase
      of the running peaks over the step (from impact on), so the episode sum is
      $-(w_{CF} \max F_{CF} + w_{AJ} \max F_{AJ}) / BW$; $w_{CF}$ = `calcaneal_weight` = 1,
      $w_{AJ}$ = `ankle_weight` = 1.
    - *effort* $= -w_{effort}\,\Delta t\,\overline{u^2}$ (mean over the six muscles),
      $w_{effort}$ = `effort_weight` = 0.1 per second.
    - *braking* (once, at impact) $= -w_{brake} \max(0, F^* - BF) / BW$, $w_{brake}$ =
      `braking_weight` = 10: braking too weakly costs more than the crash forces it saves.
    - *posture* (once, at impact) $= -w_{posture} \sum (1 + e)$ over the violated acceptance
      criteria of SPEC section 7: BF above 1200 N ($e$ = excess / BW), heel distance outside
      0-0.30 m ($e$ = distance outside / 0.05 m), HAT COM at least 0.60 m above the seat bight
      (leaving the seat; $e$ = excess / 0.05 m); $w_{posture}$ = `posture_weight` = 5.
    - *unstable* $= -$`unstable_penalty` (100) on the step where the integration fails; the
      other terms of that step are 0.

    `info` carries every term (`reward_tracking`, `reward_crash`, ...).

    ## Starting State
    The relaxed seated state at the end of the 2 s seated phase (`brake_env.seated_state`,
    identical for every episode of a parameter set), activations at the floor, belts unlocked.
    The impact time is drawn uniformly from `time_to_impact_range`; with
    `randomize_context=True` the target pedal force and the half-sine pulse's delta-v and
    duration are drawn uniformly from their ranges.  `reset(options=...)` pins any of
    `time_to_impact` (s after onset), `target_pedal_force` (N), `delta_v` (m/s) and
    `pulse_duration` (s) (a pinned delta-v or duration selects a half-sine pulse); the random
    draws are made all the same, so the generator advances identically.

    ## Episode End
    ### Termination
    1. The crash window ends: pulse duration + `params.protocol.crash_margin` (0.05 s) after
       impact (the last step is shortened to end exactly there).
    2. The integration fails (non-finite state, step underflow or too many steps):
       `info["unstable"] = True`, reward = -`unstable_penalty`, the observation is the last
       finite state (never NaN).
    ### Truncation
    None: episodes last at most (5 + 0.35) s.

    ## Information
    Every step: reward terms, `time`, `time_to_impact`, `impacted`, `pedal_force`,
    `heel_distance`, `hat_com_height`, `vehicle_acceleration`, `target_pedal_force`, the applied
    `stimulation`, running peaks `peak_F_RF`, `peak_F_AT`, `peak_F_CF`, `peak_F_AJ`,
    `peak_dorsiflexion` (0 before impact), `unstable`; after impact the frozen pre-impact
    variables `pre_impact_pedal_force`, `..._heel_distance`, `..._hip_angle`, `..._knee_angle`,
    `..._ankle_angle` (deg, clinical), `..._hat_com_height`, `..._accepted`,
    `..._rejection_reasons`.  On the final step `info["summary"]`: the fields of
    `TrialResult.to_row()` (`u_*` = stimulation at impact), the publication's regression
    prediction `predicted_F_RF/F_CF/F_AJ` for the episode's BF, HD, KA (with
    `predicted_outside_domain` and `..._negative` flags), the injury risks
    (`calcaneal_fracture_risk`: F_RF >= 4000 N, `ankle_injury_probability`: Kuppa et al. 2001 of
    F_AJ, `dorsiflexion_injury`: > 45 deg, and the same for the predicted forces), the return,
    length and scenario.

    ## Arguments
    ```python
    import gymnasium as gym
    import brake_env  # registers the environments
    env = gym.make("BrakeCrash-v0", neural_delay=0.03, tracking_weight=5.0)
    ```

    | Parameter | Type | Default | Description |
    | --- | --- | --- | --- |
    | `params` | ModelParams | SPEC.md | Model parameter record |
    | `pulse` | CrashPulse | half sine | Crash pulse (61.5 km/h, 100 ms by default) |
    | `control_frequency` | float | `100` | Control steps per second (Hz) |
    | `neural_delay` | float | `0.03` | Action-to-muscle delay (s), any value >= 0 |
    | `time_to_impact_range` | (float, float) | `(0.5, 1.5)` | Impact time after onset (s) |
    | `target_pedal_force` | float | `400` | Target pedal force (N) |
    | `randomize_context` | bool | `False` | Draw target and half-sine pulse |
    | `target_pedal_force_range` | (float, float) | `(200, 800)` | Range of the target force (N) |
    | `delta_v_range` | (float, float) | `(11.1, 19.4)` | Pulse delta-v range (m/s) |
    | `pulse_duration_range` | (float, float) | `(0.08, 0.12)` | Range of the pulse duration (s) |
    | `tracking_weight` | float | `5` | $w_{track}$ (1/s) |
    | `calcaneal_weight` | float | `1` | $w_{CF}$ |
    | `ankle_weight` | float | `1` | $w_{AJ}$ |
    | `effort_weight` | float | `0.1` | $w_{effort}$ (1/s) |
    | `braking_weight` | float | `10` | $w_{brake}$ |
    | `posture_weight` | float | `5` | $w_{posture}$ |
    | `unstable_penalty` | float | `100` | Penalty of a failed integration |
    | `observe_time_to_impact` | bool | `True` | Include the collision warning (entry 34) |
    | `raw_stimulation` | bool | `False` | Action box [0, 1] instead of [-1, 1] |
    | `render_mode` | str | `None` | `"human"`, `"rgb_array"`, `"rgb_array_list"` |
    | `render_crash_substeps` | int | `10` | Frames per crash step (slow motion) |
    | `num_threads` | int | 1 | Threads of the batch kernel (bitwise no effect) |

    ## Rendering
    `"rgb_array"` draws the cabin, the stick figure, the belts (thickness ~ tension) and force
    arrows (pedal force, Achilles tendon, ankle joint force) with matplotlib's Agg canvas (no
    OpenGL, works headless) into a (480, 640, 3) uint8 array; `"human"` shows the same in a
    matplotlib window (drawn off screen when the backend is non-interactive);
    `"rgb_array_list"` returns the frames since the last `render()`, with
    `render_crash_substeps` frames per control step once the crash has begun: recorded with
    `brake_env.envs.SlowMotionRecordVideo` (or `RecordVideo` plus `RenderCollection`), the crash
    plays in slow motion.  `metadata["render_fps"]` is 25.

    ## Vectorized environment
    `gym.make_vec("BrakeCrash-v0", num_envs=N, vectorization_mode="vector_entry_point")`
    steps all N episodes in one compiled, GIL-free call spread over the CPU cores, bitwise
    identical to N single environments (sub-env i seeded with seed + i).

    ## Version History
    * v0: Initial version (Hardin et al. 2004 model; brake-env 0.1).
    """

    metadata = {"render_modes": ["human", "rgb_array", "rgb_array_list"], "render_fps": 25}

    def __init__(self, params: ModelParams | None = None, pulse: CrashPulse | None = None,
                 control_frequency: float = DEFAULT_CONTROL_FREQUENCY,
                 neural_delay: float = DEFAULT_NEURAL_DELAY,
                 time_to_impact_range: tuple[float, float] = DEFAULT_TIME_TO_IMPACT_RANGE,
                 target_pedal_force: float = DEFAULT_TARGET_PEDAL_FORCE,
                 randomize_context: bool = False,
                 target_pedal_force_range: tuple[float, float] = DEFAULT_TARGET_PEDAL_FORCE_RANGE,
                 delta_v_range: tuple[float, float] = DEFAULT_DELTA_V_RANGE,
                 pulse_duration_range: tuple[float, float] = DEFAULT_PULSE_DURATION_RANGE,
                 tracking_weight: float = DEFAULT_CRASH_WEIGHTS["tracking"],
                 calcaneal_weight: float = DEFAULT_CRASH_WEIGHTS["calcaneal"],
                 ankle_weight: float = DEFAULT_CRASH_WEIGHTS["ankle"],
                 effort_weight: float = DEFAULT_CRASH_WEIGHTS["effort"],
                 braking_weight: float = DEFAULT_CRASH_WEIGHTS["braking"],
                 posture_weight: float = DEFAULT_CRASH_WEIGHTS["posture"],
                 unstable_penalty: float = DEFAULT_UNSTABLE_PENALTY,
                 observe_time_to_impact: bool = True,
                 raw_stimulation: bool = False,
                 render_mode: str | None = None,
                 render_crash_substeps: int = DEFAULT_RENDER_CRASH_SUBSTEPS,
                 num_threads: int | None = 1):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or "
                             f"None, got {render_mode!r}")
        self.render_mode = render_mode
        self._kwargs = dict(
            params=params, pulse=pulse, control_frequency=control_frequency,
            neural_delay=neural_delay, time_to_impact_range=time_to_impact_range,
            target_pedal_force=target_pedal_force, randomize_context=randomize_context,
            target_pedal_force_range=target_pedal_force_range, delta_v_range=delta_v_range,
            pulse_duration_range=pulse_duration_range, tracking_weight=tracking_weight,
            calcaneal_weight=calcaneal_weight, ankle_weight=ankle_weight,
            effort_weight=effort_weight, braking_weight=braking_weight,
            posture_weight=posture_weight, unstable_penalty=unstable_penalty,
            observe_time_to_impact=observe_time_to_impact, raw_stimulation=raw_stimulation,
            render_crash_substeps=render_crash_substeps, num_threads=num_threads)
        self.core = CrashCore(1, record=render_mode == "rgb_array_list", **self._kwargs)
        self.observation_space = self.core.observation_space
        self.action_space = self.core.action_space
        self.observation_names = self.core.obs_names
        self.dt = self.core.dt
        self._rows = np.zeros(1, dtype=np.int64)
        self._stim = np.zeros((1, N_MUSCLES))
        self._renderer = None
        self._frames: list[np.ndarray] = []
        self._needs_reset = True

    @property
    def params(self) -> ModelParams:
        return self.core.scenario.params

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.core.reset_row(0, self.np_random, options)
        self.core.observe_rows(self._rows)
        self._needs_reset = False
        self._frames = []
        if self.render_mode is not None:
            self._snapshot(reset=True)
        return self.core.obs[0].copy(), self.core.info_row(0, stepped=False)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (and after the episode ended)")
        self._stim[0] = _common.to_stimulation(action, self.core.raw_stimulation)
        self.core.step_rows(self._rows, self._stim)
        terminated = bool(self.core.I[0, I_DONE])
        self._needs_reset = terminated
        if self.render_mode is not None:
            self._snapshot(reset=False)
        return (self.core.obs[0].copy(), float(self.core.rew[0]), terminated, False,
                self.core.info_row(0, stepped=True))

    # ---- rendering -----------------------------------------------------------------------
    def _snapshot(self, reset: bool) -> None:
        from brake_env.envs.rendering import Snapshot

        core = self.core
        if reset:
            snaps = [(core.time_of(0), core.S[0, S_Y:S_Y + 9].copy(),
                      core.S[0, S_DIAG:S_DIAG + N_DIAG].copy(), False)]
        else:
            snaps = core.frames_of_last_step(0)
        t_imp = float(core.tti[0])
        self._pending = getattr(self, "_pending", [])
        if reset:
            self._pending = []
        for t, q, diag, crash in snaps:
            self._pending.append(Snapshot(t, q, diag, crash, t - t_imp,
                                          float(core.S[0, S_TARGET]),
                                          core.S[0, S_PEAK:S_PEAK + N_PEAKS].copy()))
        if len(self._pending) > 2000:
            self._pending = self._pending[-2000:]
        if self.render_mode == "human":
            self._draw(self._pending[-1], show=True)
            self._pending = []

    def _draw(self, snap: Any, show: bool = False) -> np.ndarray:
        from brake_env.envs.rendering import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.params, human=self.render_mode == "human",
                                      title="BrakeCrash-v0")
        return self._renderer.draw(snap, show=show)

    def render(self) -> np.ndarray | list[np.ndarray] | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to "
                            "gym.make('BrakeCrash-v0', render_mode='rgb_array')")
            return None
        pending = getattr(self, "_pending", [])
        if self.render_mode == "rgb_array_list":
            frames = [self._draw(s) for s in pending]
            self._last_snap = pending[-1] if pending else getattr(self, "_last_snap", None)
            self._pending = []
            return frames
        if pending:
            self._last_snap = pending[-1]
            self._pending = []
        snap = getattr(self, "_last_snap", None)
        if snap is None:
            from brake_env.envs.rendering import Snapshot

            snap = Snapshot(0.0, self.core.seated[:9].copy(), self.core.seated_diag.copy(), False,
                            -1.0, self.core.scenario.target_pedal_force, np.zeros(N_PEAKS))
        if self.render_mode == "human":
            self._draw(snap, show=True)
            return None
        return self._draw(snap)


__all__ = ["BrakeCrashEnv", "CrashCore", "observation_table"]
