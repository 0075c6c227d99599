"""BrakePosture-v0: the publication's braking protocol as a one-step decision."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from brake_env.envs import _common
from brake_env.envs._common import (
    DEFAULT_DELTA_V,
    DEFAULT_DELTA_V_RANGE,
    DEFAULT_PULSE_DURATION,
    DEFAULT_PULSE_DURATION_RANGE,
    DEFAULT_TARGET_PEDAL_FORCE,
    DEFAULT_TARGET_PEDAL_FORCE_RANGE,
    MAX_DELTA_V,
    MAX_PULSE_DURATION,
    MAX_TARGET_PEDAL_FORCE,
    Scenario,
    ThreadRunner,
)
from brake_env.model.pulse import CrashPulse
from brake_env.params import ModelParams
from brake_env.simulator import batch
from brake_env.simulator.derivative import N_DIAG, N_MUSCLES, N_STATE
from brake_env.simulator.integrator import (
    N_PEAKS,
    PEAK_NAMES,
    PK_F_AJ,
    PK_F_CF,
    STATUS_MESSAGES,
    STATUS_OK,
)
from brake_env.simulator.trial import belt_rest_lengths, pre_impact_variables

DEFAULT_POSTURE_WEIGHTS = {"calcaneal": 1.0, "ankle": 1.0, "braking": 10.0, "posture": 5.0}
DEFAULT_UNSTABLE_PENALTY = 100.0

OBSERVATION_NAMES = ("target_pedal_force", "delta_v", "pulse_duration")
OBSERVATION_SCALE = np.array([1.0 / 1000.0, 1.0 / DEFAULT_DELTA_V, 1.0 / DEFAULT_PULSE_DURATION])
OBSERVATION_HIGH = np.array([MAX_TARGET_PEDAL_FORCE / 1000.0, MAX_DELTA_V / DEFAULT_DELTA_V,
                             MAX_PULSE_DURATION / DEFAULT_PULSE_DURATION])
TERMS = ("crash", "braking", "posture", "unstable")


class PostureCore:
    """N BrakePosture-v0 episodes; the trials of all stepped rows run in two compiled, GIL-free
    calls (braking, crash) spread over the CPU cores."""

    def __init__(self, num_envs: int, params: ModelParams | None = None,
                 pulse: CrashPulse | None = None,
                 target_pedal_force: float = DEFAULT_TARGET_PEDAL_FORCE,
                 randomize_context: bool = False,
                 target_pedal_force_range: tuple[float, float] = DEFAULT_TARGET_PEDAL_FORCE_RANGE,
                 delta_v_range: tuple[float, float] = DEFAULT_DELTA_V_RANGE,
                 pulse_duration_range: tuple[float, float] = DEFAULT_PULSE_DURATION_RANGE,
                 calcaneal_weight: float = DEFAULT_POSTURE_WEIGHTS["calcaneal"],
                 ankle_weight: float = DEFAULT_POSTURE_WEIGHTS["ankle"],
                 braking_weight: float = DEFAULT_POSTURE_WEIGHTS["braking"],
                 posture_weight: float = DEFAULT_POSTURE_WEIGHTS["posture"],
                 unstable_penalty: float = DEFAULT_UNSTABLE_PENALTY,
                 raw_stimulation: bool = False,
                 num_threads: int | None = None):
        if int(num_envs) != num_envs or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.n = n = int(num_envs)
        self.scenario = sc = Scenario(params, pulse, target_pedal_force, randomize_context,
                                      target_pedal_force_range, delta_v_range,
                                      pulse_duration_range)
        self.weights = {
            "calcaneal": _common.check_weight("calcaneal_weight", calcaneal_weight),
            "ankle": _common.check_weight("ankle_weight", ankle_weight),
            "braking": _common.check_weight("braking_weight", braking_weight),
            "posture": _common.check_weight("posture_weight", posture_weight),
        }
        self.unstable_penalty = _common.check_weight("unstable_penalty", unstable_penalty)
        self.raw_stimulation = bool(raw_stimulation)
        self.C = _common.penalty_config(sc, self.weights)
        self.runner = ThreadRunner(num_threads)
        self.max_steps = sc.params.integrator.max_steps
        self.observation_space = spaces.Box(np.zeros(3, np.float32),
                                            OBSERVATION_HIGH.astype(np.float32), dtype=np.float32)
        self.action_space = _common.action_space(self.raw_stimulation)
        self.obs = np.zeros((n, 3), dtype=np.float32)
        self.pulses = np.zeros((n, len(sc.setup.pulse)))
        self.plen = np.zeros(n, dtype=np.int64)
        self.t_end = np.zeros(n)
        self.target = np.zeros(n)
        self.contexts: list[_common.Context | None] = [None] * n
        self.Y = np.zeros((n, N_STATE))
        self.U = np.zeros((n, N_MUSCLES))
        self.stimulation = np.zeros((n, N_MUSCLES))
        self.diag = np.zeros((n, N_DIAG))
        self.y_impact = np.zeros((n, N_STATE))
        self.belts = np.zeros((n, 2))
        self.peaks = np.zeros((n, N_PEAKS))
        self.peak_times = np.zeros((n, N_PEAKS))
        self.status_braking = np.zeros(n, dtype=np.int64)
        self.status_crash = np.zeros(n, dtype=np.int64)
        self.rew = np.zeros(n)
        self.terms = np.zeros((n, len(TERMS)))

    def reset_row(self, i: int, rng: np.random.Generator, options: dict[str, Any] | None
                  ) -> None:
        options = dict(options or {})
        unknown = set(options) - {"target_pedal_force", "delta_v", "pulse_duration"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; BrakePosture-v0 "
                             "accepts target_pedal_force, delta_v and pulse_duration")
        ctx = self.scenario.draw(rng, options)
        samples, duration = self.scenario.pulse_samples(ctx)
        if len(samples) > self.pulses.shape[1]:
            grown = np.zeros((self.n, len(samples)))
            grown[:, :self.pulses.shape[1]] = self.pulses
            self.pulses = grown
        self.pulses[i, :len(samples)] = samples
        self.pulses[i, len(samples):] = 0.0
        self.plen[i] = len(samples)
        pr = self.scenario.params.protocol
        self.t_end[i] = pr.impact_time + duration + pr.crash_margin
        self.target[i] = ctx.target_pedal_force
        dv = ctx.delta_v if not ctx.custom else float(self.scenario.pulse.delta_v)
        self.contexts[i] = _common.Context(ctx.target_pedal_force, dv, duration, ctx.custom)
        raw = np.array([ctx.target_pedal_force, dv, duration]) * OBSERVATION_SCALE
        self.obs[i] = np.clip(raw, 0.0, OBSERVATION_HIGH).astype(np.float32)

    def step_rows(self, rows: np.ndarray, stimulation: np.ndarray) -> None:
        """Run the braking trial and the crash of the given rows (stimulation (N, 6))."""
        sc = self.scenario
        setup = sc.setup
        p = sc.params
        it = p.integrator
        self.stimulation[rows] = stimulation[rows]
        self.U[rows] = np.maximum(stimulation[rows], sc.u_min)
        self.Y[rows] = setup.seated
        self.runner.run(batch.posture_braking_rows, rows, self.Y, self.U, setup.model_tuple,
                        setup.atol, it.rtol, it.max_step, it.min_step, self.max_steps, sc.u_min,
                        setup.t_seated, setup.t_ramp_end, setup.t_impact, setup.pulse_dt,
                        self.pulses, self.plen, self.diag, self.status_braking)
        ok = rows[self.status_braking[rows] == STATUS_OK]
        self.y_impact[rows] = self.Y[rows]
        for i in ok:
            self.belts[i] = belt_rest_lengths(self.Y[i], setup.model, p.belts.slack)
        self.peaks[rows] = -np.inf
        self.peak_times[rows] = 0.0
        self.status_crash[rows] = STATUS_OK
        self.runner.run(batch.posture_crash_rows, ok, self.Y, self.U, setup.model_tuple,
                        setup.atol, it.rtol, it.max_step_crash, it.min_step, self.max_steps,
                        setup.t_seated, setup.t_ramp_end, setup.t_impact, self.t_end,
                        setup.pulse_dt, self.pulses, self.plen, self.belts, self.peaks,
                        self.peak_times, self.status_crash)
        bw = sc.body_weight
        for i in rows:
            terms = self.terms[i]
            terms[:] = 0.0
            if self.status_braking[i] != STATUS_OK or self.status_crash[i] != STATUS_OK:
                terms[3] = -self.unstable_penalty
            else:
                terms[0] = -(self.weights["calcaneal"] * self.peaks[i, PK_F_CF]
                             + self.weights["ankle"] * self.peaks[i, PK_F_AJ]) / bw
                braking, posture = batch.constraint_penalty(self.diag[i], self.target[i], self.C)
                terms[1] = -braking
                terms[2] = -posture
            self.rew[i] = terms[0] + terms[1] + terms[2] + terms[3]

    def unstable(self, i: int) -> bool:
        return bool(self.status_braking[i] != STATUS_OK or self.status_crash[i] != STATUS_OK)

    def pre_impact(self, i: int) -> dict[str, Any] | None:
        if self.status_braking[i] != STATUS_OK:
            return None
        return pre_impact_variables(self.diag[i], self.y_impact[i],
                                    self.scenario.params.protocol)

    def info_reset(self, i: int) -> dict[str, Any]:
        ctx = self.contexts[i]
        return {"target_pedal_force": float(ctx.target_pedal_force),
                "delta_v": float(ctx.delta_v), "pulse_duration": float(ctx.pulse_duration)}

    def info_row(self, i: int) -> dict[str, Any]:
        info = {f"reward_{name}": float(self.terms[i, k]) for k, name in enumerate(TERMS)}
        info.update(self.info_reset(i))
        pre = self.pre_impact(i)
        if pre is not None:
            for name, value in pre.items():
                info[f"pre_impact_{name}"] = value
        crashed = not self.unstable(i)
        for k, name in enumerate(PEAK_NAMES):
            info[f"peak_{name}"] = float(self.peaks[i, k]) if crashed else 0.0
        info["unstable"] = self.unstable(i)
        info["summary"] = self.summary(i)
        return info

    def status(self, i: int) -> str:
        if self.status_braking[i] != STATUS_OK:
            return f"braking: {STATUS_MESSAGES[int(self.status_braking[i])]}"
        if self.status_crash[i] != STATUS_OK:
            return f"crash: {STATUS_MESSAGES[int(self.status_crash[i])]}"
        return "ok"

    def summary(self, i: int) -> dict[str, Any]:
        ctx = self.contexts[i]
        crashed = not self.unstable(i)
        extra = {"episode_return": float(self.rew[i]), "episode_length": 1,
                 "target_pedal_force": float(ctx.target_pedal_force),
                 "delta_v": float(ctx.delta_v), "pulse_duration": float(ctx.pulse_duration),
                 "belt_rest_lap": float(self.belts[i, 0]) if crashed else math.nan,
                 "belt_rest_shoulder": float(self.belts[i, 1]) if crashed else math.nan}
        return _common.summary(self.stimulation[i], self.pre_impact(i),
                               self.peaks[i] if crashed else None,
                               self.peak_times[i] if crashed else None, self.unstable(i),
                               self.status(i), extra)

    def close(self) -> None:
        self.runner.close()


class BrakePostureEnv(_common.RenderedEnvMixin, gym.Env):
    r"""
    ## Description
    The protocol of Hardin, Su & van den Bogert (J Biomech Eng 2004) as a one-step decision:
    choose the six right-leg muscle stimulations of a braking driver, who then ramps them up
    from the relaxed seated posture over 0.5 s, holds them for 0.5 s and is hit by a frontal
    crash (default half-sine pulse, 61.5 km/h in 100 ms).  The pre-impact posture (pedal force
    BF, heel distance HD, knee angle KA, ...) decides the peak calcaneal and ankle joint forces
    of the crash.  The goal: brake with at least the target pedal force, stay seated with the
    heel within 0-0.30 m of the toepan, and keep the peak forces low.  The episode's numbers are
    bitwise those of `brake_env.simulate_trial(stimulation)`.

    ## Action Space
    `Box(-1, 1, (6,), float32)`: target stimulation of each muscle, $u = (a + 1) / 2 \in
    [0, 1]$ (`raw_stimulation=True`: `Box(0, 1, (6,))`, $u = a$).  Finite values outside the
    box are clipped; NaN, inf or a wrong shape raise `ValueError`.

    | Num | Action | Control Min | Control Max | Muscle | Unit |
    | --- | --- | --- | --- | --- | --- |
    | 0 | target stimulation, glutei | -1 | 1 | glutei | 1 (u in [0, 1]) |
    | 1 | target stimulation, hamstrings | -1 | 1 | hamstrings | 1 (u in [0, 1]) |
    | 2 | target stimulation, rect. fem. | -1 | 1 | rectus_femoris | 1 (u in [0, 1]) |
    | 3 | target stimulation, vasti | -1 | 1 | vasti | 1 (u in [0, 1]) |
    | 4 | target stimulation, gastrocn. | -1 | 1 | gastrocnemius | 1 (u in [0, 1]) |
    | 5 | target stimulation, soleus | -1 | 1 | soleus | 1 (u in [0, 1]) |

    ## Observation Space
    `Box(0, high, (3,), float32)`: the episode's context, constant by default (target pedal
    force 400 N and the constructor's pulse), drawn uniformly per episode with
    `randomize_context=True` (half-sine pulses) or pinned by `reset(options=...)`.

    | Num | Observation | Unit | Multiplier | Min | Max |
    | --- | --- | --- | --- | --- | --- |
    | 0 | target pedal force | N | 1e-3 | 0 | 2 |
    | 1 | crash pulse delta-v | m/s | 1 / 17.083 | 0 | 2 |
    | 2 | crash pulse duration | s | 1 / 0.1 | 0 | 3 |

    Randomized ranges (arguments): target 200-800 N, delta-v 40-70 km/h (11.1-19.4 m/s),
    duration 0.08-0.12 s.

    ## Rewards
    ***reward*** *=* *crash + braking + posture + unstable*, with $BW$ the body weight (751 N):

    - *crash* $= -(w_{CF} \max F_{CF} + w_{AJ} \max F_{AJ}) / BW$, the peaks over the crash
      window; $w_{CF}$ = `calcaneal_weight` = 1, $w_{AJ}$ = `ankle_weight` = 1.
    - *braking* $= -w_{brake} \max(0, F^* - BF) / BW$ with $F^*$ the target pedal force;
      $w_{brake}$ = `braking_weight` = 10.  Not braking (BF about 3 N) costs 5.3 at the default
      target, far more than the 1-2 it saves in crash forces.
    - *posture* $= -w_{posture} \sum (1 + e)$ over the violated acceptance criteria of SPEC
      section 7: BF above 1200 N ($e$ = excess / BW), HD outside 0-0.30 m ($e$ = distance
      outside / 0.05 m), HAT COM at least 0.60 m above the seat bight ($e$ = excess / 0.05 m);
      $w_{posture}$ = `posture_weight` = 5.
    - *unstable* $= -$`unstable_penalty` (100) if the braking or crash phase cannot be
      integrated (the other terms are then 0).

    ## Starting State
    The relaxed seated state after the 2 s seated phase (cached, identical for every episode).
    The observation only describes the scenario.

    ## Episode End
    ### Termination
    Always after the single step.
    ### Truncation
    None.

    ## Information
    `reset`: the context (`target_pedal_force`, `delta_v`, `pulse_duration`).  `step`: the
    reward terms (`reward_crash`, `reward_braking`, `reward_posture`, `reward_unstable`), the
    pre-impact variables (`pre_impact_pedal_force`, `..._heel_distance`, `..._hip_angle`,
    `..._knee_angle`, `..._ankle_angle` in deg, `..._hat_com_height`, `..._accepted`,
    `..._rejection_reasons`), the peaks (`peak_F_RF`, `peak_F_AT`, `peak_F_CF`, `peak_F_AJ`,
    `peak_dorsiflexion`), `unstable` and `summary`: the fields of `TrialResult.to_row()`, the
    publication's regression prediction for the episode's BF, HD, KA (`predicted_F_RF`,
    `predicted_F_CF`, `predicted_F_AJ`, flags `predicted_outside_domain`, `..._negative`) and the
    injury risks (`calcaneal_fracture_risk`: F_RF >= 4000 N, `ankle_injury_probability`: Kuppa
    et al. 2001 of F_AJ, `dorsiflexion_injury`: > 45 deg, also for the predicted forces).

    ## Arguments
    ```python
    import gymnasium as gym
    import brake_env  # registers the environments
    env = gym.make("BrakePosture-v0", target_pedal_force=500.0, randomize_context=True)
    ```

    | Parameter | Type | Default | Description |
    | --- | --- | --- | --- |
    | `params` | ModelParams | SPEC.md | Model parameter record |
    | `pulse` | CrashPulse | half sine | Crash pulse of the constant context |
    | `target_pedal_force` | float | `400` | $F^*$ (N) |
    | `randomize_context` | bool | `False` | Draw target and half-sine pulse per episode |
    | `target_pedal_force_range` | (float, float) | `(200, 800)` | Range of $F^*$ (N) |
    | `delta_v_range` | (float, float) | `(11.1, 19.4)` | Range of the pulse delta-v (m/s) |
    | `pulse_duration_range` | (float, float) | `(0.08, 0.12)` | Range of the pulse duration (s) |
    | `calcaneal_weight` | float | `1` | $w_{CF}$ |
    | `ankle_weight` | float | `1` | $w_{AJ}$ |
    | `braking_weight` | float | `10` | $w_{brake}$ |
    | `posture_weight` | float | `5` | $w_{posture}$ |
    | `unstable_penalty` | float | `100` | Penalty of a failed integration |
    | `raw_stimulation` | bool | `False` | Action box [0, 1] instead of [-1, 1] |
    | `render_mode` | str | `None` | `"human"` or `"rgb_array"` |

    ## Rendering
    `"rgb_array"`: the cabin, the stick figure, the belts and the force arrows at impact (after
    the step; the seated posture before it), a (480, 640, 3) uint8 array drawn with matplotlib's
    Agg canvas (headless); `"human"` shows it in a matplotlib window.

    ## Vectorized environment
    `gym.make_vec("BrakePosture-v0", num_envs=N, vectorization_mode="vector_entry_point")` runs
    the trials of all N environments in two compiled calls over the CPU cores.

    ## Version History
    * v0: Initial version (Hardin et al. 2004 protocol; brake-env 0.1).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 1}

    def __init__(self, params: ModelParams | None = None, pulse: CrashPulse | None = None,
                 target_pedal_force: float = DEFAULT_TARGET_PEDAL_FORCE,
                 randomize_context: bool = False,
                 target_pedal_force_range: tuple[float, float] = DEFAULT_TARGET_PEDAL_FORCE_RANGE,
                 delta_v_range: tuple[float, float] = DEFAULT_DELTA_V_RANGE,
                 pulse_duration_range: tuple[float, float] = DEFAULT_PULSE_DURATION_RANGE,
                 calcaneal_weight: float = DEFAULT_POSTURE_WEIGHTS["calcaneal"],
                 ankle_weight: float = DEFAULT_POSTURE_WEIGHTS["ankle"],
                 braking_weight: float = DEFAULT_POSTURE_WEIGHTS["braking"],
                 posture_weight: float = DEFAULT_POSTURE_WEIGHTS["posture"],
                 unstable_penalty: float = DEFAULT_UNSTABLE_PENALTY,
                 raw_stimulation: bool = False,
                 render_mode: str | None = None,
                 num_threads: int | None = 1):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or "
                             f"None, got {render_mode!r}")
        self.render_mode = render_mode
        self.core = PostureCore(
            1, params=params, pulse=pulse, target_pedal_force=target_pedal_force,
            randomize_context=randomize_context, target_pedal_force_range=target_pedal_force_range,
            delta_v_range=delta_v_range, pulse_duration_range=pulse_duration_range,
            calcaneal_weight=calcaneal_weight, ankle_weight=ankle_weight,
            braking_weight=braking_weight, posture_weight=posture_weight,
            unstable_penalty=unstable_penalty, raw_stimulation=raw_stimulation,
            num_threads=num_threads)
        self.observation_space = self.core.observation_space
        self.action_space = self.core.action_space
        self.observation_names = OBSERVATION_NAMES
        self._rows = np.zeros(1, dtype=np.int64)
        self._stim = np.zeros((1, N_MUSCLES))
        self._renderer = None
        self._stepped = False
        self._needs_reset = True

    @property
    def params(self) -> ModelParams:
        return self.core.scenario.params

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.core.reset_row(0, self.np_random, options)
        self._stepped = False
        self._needs_reset = False
        if self.render_mode == "human":
            self.render()
        return self.core.obs[0].copy(), self.core.info_reset(0)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise RuntimeError("call reset() before step(): BrakePosture-v0 episodes are one "
                               "step long")
        self._stim[0] = _common.to_stimulation(action, self.core.raw_stimulation)
        self.core.step_rows(self._rows, self._stim)
        self._stepped = True
        self._needs_reset = True
        if self.render_mode == "human":
            self.render()
        return (self.core.obs[0].copy(), float(self.core.rew[0]), True, False,
                self.core.info_row(0))

    def render(self) -> np.ndarray | None:
        from brake_env.envs.rendering import Renderer, Snapshot

        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to "
                            "gym.make('BrakePosture-v0', render_mode='rgb_array')")
            return None
        core = self.core
        if self._stepped and core.status_braking[0] == STATUS_OK:
            q, diag, crash = core.y_impact[0, :9], core.diag[0], False
            peaks = core.peaks[0] if not core.unstable(0) else np.zeros(N_PEAKS)
            snap = Snapshot(float(core.scenario.params.protocol.braking_duration), q, diag,
                            crash, 0.0, float(core.target[0]), peaks)
        else:
            from brake_env.simulator.derivative import evaluate

            seated = core.scenario.setup.seated
            _, diag, _ = evaluate(seated, np.full(6, core.scenario.u_min),
                                  model=core.scenario.setup.model)
            snap = Snapshot(0.0, seated[:9], diag, False, -1.0, float(core.target[0]),
                            np.zeros(N_PEAKS))
        if self._renderer is None:
            self._renderer = Renderer(self.params, human=self.render_mode == "human",
                                      title="BrakePosture-v0")
        frame = self._renderer.draw(snap, show=self.render_mode == "human")
        return None if self.render_mode == "human" else frame


__all__ = ["BrakePostureEnv", "PostureCore"]
