"""BrakeCrash-v0: closed-loop muscle control of a braking driver through a frontal crash."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from brake_env._jit import DirectCall
from brake_env.envs.actions import action_space, to_stimulation
from brake_env.envs.closed_loop import (
    END_TOLERANCE,
    N_OBS_RAW,
    N_TERMS,
    OBS_TIME_TO_IMPACT,
    ControlTiming,
    ObservationScale,
    allocate_episodes,
    observe_rows,
    step_rows,
)
from brake_env.envs.config import MAX_TIME_TO_IMPACT, CrashConfig, check_number
from brake_env.envs.rendering import FrameRecorder, Snapshot
from brake_env.envs.rewards import CRASH_TERMS, reward_weights
from brake_env.envs.scenario import (
    CONTEXT_OPTIONS,
    Context,
    PulseTable,
    Scenario,
    check_reset_options,
)
from brake_env.envs.summary import episode_summary
from brake_env.model.body import N_COORDS
from brake_env.model.pulse import CrashPulse
from brake_env.params import COORDINATE_NAMES, MAX_NUM_ENVS, MUSCLE_NAMES, ModelParams, whole_number
from brake_env.presets import CURRENT_VERSION, version_params
from brake_env.simulator.derivative import D_ACCEL, D_BF, D_HAT_HEIGHT, D_HD, N_MUSCLES, evaluate
from brake_env.simulator.integrator import N_PEAKS, PEAK_NAMES, STATUS_MESSAGES
from brake_env.simulator.protocol import crash_end_time, pre_impact_variables
from brake_env.simulator.runner import ThreadRunner

RESET_OPTIONS = ("time_to_impact", *CONTEXT_OPTIONS)
"""``reset(options=...)`` keys of BrakeCrash-v0."""

RECORD_MARGIN = 4
"""Recorded states per control step beyond the render substeps (the step's ends)."""

_INFO_KEYS = ("time", "time_to_impact", "impacted", "pedal_force", "heel_distance",
              "hat_com_height", "vehicle_acceleration", "target_pedal_force", "stimulation",
              *(f"peak_{name}" for name in PEAK_NAMES), "unstable")
_STEP_INFO_KEYS = (*(f"reward_{name}" for name in CRASH_TERMS), *_INFO_KEYS)
"""Info keys of :meth:`CrashCore.info_row` before the pre-impact variables, without and with
the reward terms (first, in the order of their array)."""
_NO_PEAKS = (0.0,) * N_PEAKS


def observation_table(params: ModelParams) -> list[tuple[str, str, float, float, float, float]]:
    """Rows (name, unit, offset, multiplier, low, high) of the raw observation (36 entries):
    obs = clip((raw - offset) x multiplier, low, high)."""
    rows: list[tuple[str, str, float, float, float, float]] = [
        ("x_hip", "m", -0.8, 10.0, -10.0, 10.0),
        ("y_hip", "m", 0.25, 10.0, -10.0, 10.0),
    ]
    angles = COORDINATE_NAMES[2:]
    for name in angles:
        rows.append((name, "rad", 0.0, 1.0, -5.0, 5.0))
    rows.append(("v_x_hip", "m/s", 0.0, 0.1, -10.0, 10.0))
    rows.append(("v_y_hip", "m/s", 0.0, 0.1, -10.0, 10.0))
    for name in angles:
        rows.append(("omega_" + name[len("theta_"):], "rad/s", 0.0, 0.1, -10.0, 10.0))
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
    if len(rows) != N_OBS_RAW:
        raise AssertionError(f"observation table has {len(rows)} rows, expected {N_OBS_RAW}")
    return rows


class CrashCore:
    """N independent BrakeCrash-v0 episodes as rows of the compiled kernel's
    :class:`~brake_env.envs.closed_loop.EpisodeRows`.

    Both :class:`BrakeCrashEnv` (N = 1) and :class:`~brake_env.envs.vector.BrakeCrashVectorEnv`
    drive one of these, so single and vector environments share every line of numerics and of
    the info they report.
    """

    def __init__(self, num_envs: int, params: ModelParams | None = None,
                 pulse: CrashPulse | None = None, config: CrashConfig | None = None,
                 num_threads: int | None = None, record: bool = False):
        self.n = n = whole_number("num_envs", num_envs, 1, MAX_NUM_ENVS)
        self.config = cfg = config if config is not None else CrashConfig()
        self.scenario = sc = Scenario(params, pulse, cfg)
        self.raw_stimulation = cfg.raw_stimulation
        self.dt = cfg.dt
        self.runner = ThreadRunner(num_threads)
        self._step_rows = DirectCall(step_rows)
        delay_steps = math.floor(cfg.neural_delay / self.dt + 1e-9)
        remainder = cfg.neural_delay - delay_steps * self.dt
        if remainder < 1e-12:
            remainder = 0.0
        self.timing = ControlTiming(
            t0=float(sc.setup.protocol.t_seated), dt=self.dt, delay_steps=int(delay_steps),
            delay_remainder=float(remainder), history_length=int(delay_steps) + 2,
            record_dt=self.dt / cfg.render_crash_substeps)
        self.protocol = sc.setup.protocol
        self.model = sc.setup.model
        self.weights = reward_weights(cfg.weights, sc.body_weight)
        table = observation_table(sc.params)
        self.obs_table = table
        keep = [k for k in range(N_OBS_RAW)
                if cfg.observe_time_to_impact or k != OBS_TIME_TO_IMPACT]
        self.scale = ObservationScale(
            offset=np.array([r[2] for r in table]), multiplier=np.array([r[3] for r in table]),
            low=np.array([r[4] for r in table]), high=np.array([r[5] for r in table]),
            show_time_to_impact=bool(cfg.observe_time_to_impact))
        self.obs_names = tuple(table[k][0] for k in keep)
        self.observation_space = spaces.Box(self.scale.low[keep].astype(np.float32),
                                            self.scale.high[keep].astype(np.float32),
                                            dtype=np.float32)
        self.action_space = action_space(self.raw_stimulation)
        self.seated = sc.setup.seated
        _, self.seated_diag, _ = evaluate(self.seated, np.full(N_MUSCLES, sc.u_min),
                                          model=self.model)
        self.record = bool(record)
        capacity = cfg.render_crash_substeps + RECORD_MARGIN if self.record else 0
        self.pulse_table = PulseTable(n, len(sc.setup.pulse_samples))
        self.rows = allocate_episodes(n, self.timing.history_length,
                                      len(sc.setup.pulse_samples), capacity)
        self.obs = np.zeros((n, len(keep)), dtype=np.float32)
        self.rew = np.zeros(n)
        self.terms = np.zeros((n, N_TERMS))
        self.episode_return = np.zeros(n)
        self.episode_length = np.zeros(n, dtype=np.int64)
        self.stimulation_at_impact = np.zeros((n, N_MUSCLES))
        self.time_to_impact = np.zeros(n)
        self.contexts: list[Context | None] = [None] * n
        self.pre_impact: list[dict[str, Any] | None] = [None] * n

    # ---- episodes ------------------------------------------------------------------------
    def reset_row(self, i: int, rng: np.random.Generator, options: dict[str, Any] | None
                  ) -> None:
        """Start a new episode in row i, drawing its scenario from ``rng`` (``options`` pins
        ``time_to_impact``, ``target_pedal_force``, ``delta_v``, ``pulse_duration``)."""
        options = check_reset_options(options, RESET_OPTIONS, CrashConfig.ENV_ID)
        tti = float(rng.uniform(*self.config.time_to_impact_range))
        ctx = self.scenario.draw(rng, options)
        if "time_to_impact" in options:
            tti = check_number("options['time_to_impact']", options["time_to_impact"], 0.0,
                               MAX_TIME_TO_IMPACT)
        samples, duration = self.scenario.pulse_samples(ctx)
        self.pulse_table.set(i, samples)
        r = self.rows
        if r.pulses.shape[1] != self.pulse_table.samples.shape[1]:
            self.rows = r = r._replace(pulses=self.pulse_table.samples,
                                       pulse_length=self.pulse_table.length)
        else:
            r.pulses[i] = self.pulse_table.samples[i]
            r.pulse_length[i] = self.pulse_table.length[i]
        t0 = self.timing.t0
        r.state[i] = self.seated
        r.step_size[i] = self.scenario.params.integrator.max_step
        r.t_impact[i] = t0 + tti
        r.t_end[i] = crash_end_time(t0 + tti, duration, self.protocol.crash_margin)
        r.belt_state[i] = 0.0
        r.peaks[i] = -np.inf
        r.peak_times[i] = 0.0
        r.peak_offsets[i] = 0.0
        r.credited[i] = 0.0
        r.target[i] = ctx.target_pedal_force
        r.diagnostics[i] = self.seated_diag
        r.impact_diagnostics[i] = 0.0
        r.impact_state[i] = 0.0
        r.stimulation[i] = self.scenario.u_min
        r.history[i] = self.scenario.u_min
        r.step[i] = 0
        r.impacted[i] = False
        r.done[i] = False
        r.status[i] = 0
        r.evaluations[i] = 0
        r.record_count[i] = 0
        r.end_evaluation.valid[i] = False
        self.episode_return[i] = 0.0
        self.episode_length[i] = 0
        self.stimulation_at_impact[i] = 0.0
        self.contexts[i] = self.scenario.described(ctx, duration)
        self.time_to_impact[i] = tti
        self.pre_impact[i] = None

    def observe_rows(self, select: np.ndarray) -> None:
        observe_rows(select, self.rows, self.timing, self.scale, self.obs)

    def step_rows(self, select: np.ndarray, stimulation: np.ndarray) -> None:
        """Advance the selected rows by one control interval (stimulation (N, 6) in [0, 1])."""
        r = self.rows
        was = r.impacted[select].copy()
        r.record_count[select] = 0
        self.runner.run(self._step_rows, select, r, stimulation, self.model, self.protocol,
                        self.timing, self.weights, self.scale, self.obs, self.rew, self.terms)
        for i in select[r.impacted[select] & ~was]:
            self._freeze_impact(i)
        self.episode_return[select] += self.rew[select]
        self.episode_length[select] += 1

    def step_row(self, select: np.ndarray, stimulation: np.ndarray) -> None:
        """:meth:`step_rows` for one row, ``select`` of length 1, on the calling thread: the
        same work with scalar bookkeeping (a fifth of the Python time of a single env's step
        went into the one-row fancy indexing)."""
        i = int(select[0])
        r = self.rows
        was = bool(r.impacted[i])
        r.record_count[i] = 0
        self._step_rows(select, r, stimulation, self.model, self.protocol, self.timing,
                        self.weights, self.scale, self.obs, self.rew, self.terms)
        if not was and r.impacted[i]:
            self._freeze_impact(i)
        self.episode_return[i] += self.rew[i]
        self.episode_length[i] += 1

    def _freeze_impact(self, i: int) -> None:
        r = self.rows
        self.stimulation_at_impact[i] = r.stimulation[i]
        self.pre_impact[i] = pre_impact_variables(r.impact_diagnostics[i], r.impact_state[i],
                                                  self.protocol)

    # ---- information ---------------------------------------------------------------------
    def elapsed(self, select: np.ndarray | slice) -> np.ndarray:
        """Time since braking onset (s) of the selected rows (indices or a slice)."""
        r = self.rows
        t0 = self.timing.t0
        t = t0 + r.step[select] * self.dt
        t_end = r.t_end[select]
        return np.where(r.done[select] & (t >= t_end - END_TOLERANCE), t_end, t) - t0

    def info_arrays(self, select: np.ndarray | slice) -> dict[str, np.ndarray]:
        """The per-step info entries of the selected rows (indices or a slice), each an array
        over them (the reward terms and the pre-impact variables are added by the callers)."""
        r = self.rows
        t = self.elapsed(select)
        impacted = r.impacted[select]
        d = r.diagnostics[select]
        info = {
            "time": t,
            "time_to_impact": self.time_to_impact[select] - t,
            "impacted": impacted,
            "pedal_force": d[:, D_BF],
            "heel_distance": d[:, D_HD],
            "hat_com_height": d[:, D_HAT_HEIGHT],
            "vehicle_acceleration": d[:, D_ACCEL],
            "target_pedal_force": r.target[select],
            "stimulation": r.stimulation[select],
        }
        peaks = np.where(impacted[:, None], r.peaks[select], 0.0).T.copy()
        for k, name in enumerate(PEAK_NAMES):
            info[f"peak_{name}"] = peaks[k]
        info["unstable"] = r.status[select] != 0
        return info

    def info_row(self, i: int, stepped: bool) -> dict[str, Any]:
        """The info dict of row i (reward terms only after a step): the entries of
        :meth:`info_arrays` for that row as Python scalars, made as one dict from one
        ``tolist()`` per array (a single environment's step is short enough that one-row
        array operations, numpy scalars and a dict grown piece by piece cost a tenth of it);
        the arithmetic is info_arrays' IEEE operations, and a test holds the two equal."""
        r = self.rows
        done = bool(r.done[i])
        t0 = self.timing.t0
        t = t0 + int(r.step[i]) * self.dt
        t_end = float(r.t_end[i])
        if done and t >= t_end - END_TOLERANCE:
            t = t_end
        t = t - t0
        impacted = bool(r.impacted[i])
        d = r.diagnostics[i].tolist()
        values = [t, float(self.time_to_impact[i]) - t, impacted, d[D_BF], d[D_HD],
                  d[D_HAT_HEIGHT], d[D_ACCEL], float(r.target[i]), r.stimulation[i].copy(),
                  *(r.peaks[i].tolist() if impacted else _NO_PEAKS), int(r.status[i]) != 0]
        if stepped:
            info = dict(zip(_STEP_INFO_KEYS, self.terms[i].tolist() + values, strict=True))
        else:
            info = dict(zip(_INFO_KEYS, values, strict=True))
        pre = self.pre_impact[i]
        if pre is not None:
            for name, value in pre.items():
                info[f"pre_impact_{name}"] = value
        if stepped and done:
            info["summary"] = self.summary(i)
        return info

    def summary(self, i: int) -> dict[str, Any]:
        r = self.rows
        impacted = bool(r.impacted[i])
        unstable = bool(r.status[i] != 0)
        crashed = impacted and not unstable
        status = "ok"
        if unstable:
            phase = "crash" if impacted else "braking"
            status = f"{phase}: {STATUS_MESSAGES[int(r.status[i])]}"
        ctx = self.contexts[i]
        extra = {
            "episode_return": float(self.episode_return[i]),
            "episode_length": int(self.episode_length[i]),
            "time_to_impact": float(self.time_to_impact[i]),
            "target_pedal_force": float(r.target[i]),
            "delta_v": float(ctx.delta_v) if ctx else math.nan,
            "pulse_duration": float(ctx.pulse_duration) if ctx else math.nan,
            "belt_rest_lap": float(r.belt_state[i, 0]),
            "belt_rest_shoulder": float(r.belt_state[i, 1]),
            "crash_return": -float(self.weights.calcaneal * r.credited[i, 0]
                                   + self.weights.ankle * r.credited[i, 1])
            / self.weights.body_weight,
        }
        return episode_summary(self.stimulation_at_impact[i], self.pre_impact[i],
                               r.peaks[i] if crashed else None,
                               r.peak_times[i] if crashed else None, unstable, status, extra)

    def snapshot(self, i: int) -> Snapshot:
        """What a frame of row i shows now."""
        r = self.rows
        t = float(self.elapsed(slice(i, i + 1))[0])
        return Snapshot(t, r.state[i, :N_COORDS].copy(), r.diagnostics[i].copy(),
                        bool(r.impacted[i]), t - float(self.time_to_impact[i]),
                        float(r.target[i]), r.peaks[i].copy())

    def frames_of_last_step(self, i: int) -> list[Snapshot]:
        """Snapshots of the last step for rendering: the final state before impact; once the
        crash has begun, the impact state (in the step of the impact) and one frame every
        ``dt / render_crash_substeps`` to the end of the step.

        The crash frames lie on that grid exactly: the recording holds the integrator's own
        states (the first at or after each grid time, whose steps reach 1 ms), and a frame
        between two of them is their linear interpolation, for the picture only."""
        r = self.rows
        n = int(r.record_count[i])
        if not (r.impacted[i] and n):
            return [self.snapshot(i)]
        t0 = self.timing.t0
        tti = float(self.time_to_impact[i])
        t_start = t0 + (r.step[i] - 1) * self.dt
        t_stop = float(r.record_time[i, n - 1])
        crash_start = max(t_start, float(r.t_impact[i]))
        times = r.record_time[i, :n]
        # The crash part's samples, from its first state (in the step of the impact, the impact
        # state is recorded twice: last of the pre-impact part, first of the crash part).
        first = int(np.searchsorted(times, crash_start + 1e-12, side="right")) - 1
        times = times[first:]
        states = r.record_state[i, first:n, :N_COORDS]
        diagnostics = r.record_diagnostics[i, first:n]
        grid_dt = self.timing.record_dt
        frame_times = list(crash_start + grid_dt * np.arange(
            0, math.floor((t_stop - crash_start) / grid_dt + 1e-9) + 1))
        if t_stop - frame_times[-1] > 1e-12:
            frame_times.append(t_stop)
        if crash_start <= t_start + 1e-12:
            frame_times = frame_times[1:]      # the previous step's last frame
        out = []
        for t in frame_times:
            k = min(int(np.searchsorted(times, t - 1e-12)), len(times) - 1)
            if k == 0 or abs(times[k] - t) <= 1e-12:
                q, diag = states[k].copy(), diagnostics[k].copy()
            else:
                w = (t - times[k - 1]) / (times[k] - times[k - 1])
                q = states[k - 1] + w * (states[k] - states[k - 1])
                diag = diagnostics[k - 1] + w * (diagnostics[k] - diagnostics[k - 1])
            out.append(Snapshot(float(t - t0), q, diag, True, float(t - t0) - tti,
                                float(r.target[i]), r.peaks[i].copy()))
        return out or [self.snapshot(i)]

    def close(self) -> None:
        self.runner.close()


class BrakeCrashEnv(gym.Env):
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
    `peak_dorsiflexion` and of the kinematic checks (`peak_torso_pitch`, ...,
    `peak_knee_panel_depth`: every name of `brake_env.simulator.integrator.PEAK_NAMES`; 0
    before impact), `unstable`; after impact the frozen pre-impact
    variables `pre_impact_pedal_force`, `..._heel_distance`, `..._hip_angle`, `..._knee_angle`,
    `..._ankle_angle` (deg, clinical), `..._hat_com_height`, `..._achilles_force` (N),
    `..._hip_seat_height` (m), `..._kinetic_energy` (J), `..._accepted`,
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
    | `params` | ModelParams or dict | the version's | Model parameters (see below) |
    | `version` | str | the id's | Parameter preset: `"v0"` or `"v1"` (see below) |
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

    `version` is set by the id (`-v0`: `"v0"`, `-v1`: `"v1"`; the class alone: `"v1"`), and
    names the model defaults of `brake_env.presets.version_defaults`.  `params` as a dict of
    groups, `params={"contacts": {"friction": 0.8}}`, changes those values of the version's
    defaults and keeps every other (`brake_env.presets.version_params`); a `ModelParams` is taken
    as it is, whatever the version.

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
    * v0: Initial version (Hardin et al. 2004 model; brake-env 0.1, unreleased).  Its numbers
      changed before release with the integrator, ROS34PW2 instead of ROS2:
      `params.integrator` with `method="ros2"`, `max_step=2e-3`, `max_step_crash=2e-4` gives
      the earlier ones (within the cross-machine tolerance).  They changed again with the
      calibrated cabin of round 4 (52 deg toepan, the seated fit) and the belt damping's onset
      (parameter hash `e4639343ee9465c2`); `tests/golden_rollouts.py`'s `ROS2_RECORD_PHYSICS`
      restores the physics before it.
      The info gained `peak_seat_force` later, with no number changed.  The numbers then moved
      in their last bits only, within the cross-machine tolerance (docs/reproducibility.md), when
      the starting posture, the integrator's coefficients and the kinetic energy stopped
      depending on the CPU's BLAS and LAPACK kernels; no physics changed.
      The info gained `peak_foot_penetration` and `pre_impact_pedal_lever_arm` later (issue
      24), with no number changed.
    * v1: the crash-fidelity physics of issue 24 (docs/crash_fidelity.md): seat and foot laws
      that stiffen progressively beyond their published range (no more 20-376 kN seat forces
      or feet 6 cm in the toepan), the right foot braking on a pedal pad whose force stays
      square to the sole, and the cabin recalibrated to the braking and the released crash
      targets together (seat bight (-0.891, 0.212) m, pan 6.2 deg, back 30.6 deg, toepan
      52.1 deg, ankle reference 61.1 deg).  The crash forces reach the publication's means;
      the braking postures' spread is narrower than Table 2's.  v0 keeps brake-env's defaults
      of parameter hash e4639343ee9465c2 (preset `v0`).
    """

    metadata = {"render_modes": ["human", "rgb_array", "rgb_array_list"], "render_fps": 25}

    def __init__(self, params: ModelParams | Mapping[str, Any] | None = None,
                 pulse: CrashPulse | None = None, render_mode: str | None = None,
                 num_threads: int | None = 1, config: CrashConfig | None = None,
                 version: str = CURRENT_VERSION, **options: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or "
                             f"None, got {render_mode!r}")
        self.render_mode = render_mode
        self.version = version
        self.config = CrashConfig.from_options(config, **options)
        self.core = CrashCore(1, version_params(version, params), pulse, self.config,
                              num_threads,
                              record=render_mode == "rgb_array_list")
        self.observation_space = self.core.observation_space
        self.action_space = self.core.action_space
        self.observation_names = self.core.obs_names
        self.dt = self.core.dt
        self._rows = np.zeros(1, dtype=np.int64)
        self._stim = np.zeros((1, N_MUSCLES))
        self._frames = FrameRecorder(self.params, human=render_mode == "human",
                                     title=f"BrakeCrash-{version}")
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
        if self.render_mode is not None:
            self._frames.restart([self.core.snapshot(0)])
        return self.core.obs[0].copy(), self.core.info_row(0, stepped=False)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (and after the episode ended)")
        self._stim[0] = to_stimulation(action, self.core.raw_stimulation)
        self.core.step_row(self._rows, self._stim)
        terminated = bool(self.core.rows.done[0])
        self._needs_reset = terminated
        if self.render_mode is not None:
            self._frames.add(self.core.frames_of_last_step(0))
        return (self.core.obs[0].copy(), float(self.core.rew[0]), terminated, False,
                self.core.info_row(0, stepped=True))

    def render(self) -> np.ndarray | list[np.ndarray] | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to "
                            "gym.make('BrakeCrash-v0', render_mode='rgb_array')")
            return None
        if self.render_mode == "rgb_array_list":
            return self._frames.take_frames()
        snap = self._frames.latest()
        if snap is None:
            snap = Snapshot(0.0, self.core.seated[:N_COORDS].copy(),
                            self.core.seated_diag.copy(), False, -1.0,
                            self.config.target_pedal_force, np.zeros(N_PEAKS))
        if self.render_mode == "human":
            self._frames.draw(snap, show=True)
            return None
        return self._frames.draw(snap)

    def close(self) -> None:
        self._frames.close()
        self.core.close()


__all__ = ["BrakeCrashEnv", "CrashCore", "observation_table"]
