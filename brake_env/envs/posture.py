"""BrakePosture-v0: the publication's braking protocol as a one-step decision."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from brake_env.envs.actions import action_space, to_stimulation
from brake_env.envs.config import (
    MAX_DELTA_V,
    MAX_PULSE_DURATION,
    MAX_TARGET_PEDAL_FORCE,
    PostureConfig,
)
from brake_env.envs.rendering import FrameRecorder, Snapshot
from brake_env.envs.rewards import POSTURE_TERMS, posture_rewards, reward_weights
from brake_env.envs.scenario import (
    CONTEXT_OPTIONS,
    Context,
    PulseTable,
    Scenario,
    check_reset_options,
)
from brake_env.envs.summary import episode_summary
from brake_env.model.body import N_COORDS
from brake_env.model.pulse import DEFAULT_DELTA_V, DEFAULT_PULSE_DURATION, CrashPulse
from brake_env.params import MAX_NUM_ENVS, ModelParams, whole_number
from brake_env.presets import CURRENT_VERSION, version_params
from brake_env.simulator.batch import CRASH_ALWAYS, allocate_trials, trial_rows
from brake_env.simulator.derivative import N_MUSCLES, evaluate
from brake_env.simulator.integrator import N_PEAKS, PEAK_NAMES, STATUS_MESSAGES, STATUS_OK
from brake_env.simulator.protocol import crash_end_time, pre_impact_variables
from brake_env.simulator.runner import ThreadRunner

OBSERVATION_NAMES = CONTEXT_OPTIONS
OBSERVATION_SCALE = np.array([1.0 / 1000.0, 1.0 / DEFAULT_DELTA_V, 1.0 / DEFAULT_PULSE_DURATION])
OBSERVATION_HIGH = np.array([MAX_TARGET_PEDAL_FORCE / 1000.0, MAX_DELTA_V / DEFAULT_DELTA_V,
                             MAX_PULSE_DURATION / DEFAULT_PULSE_DURATION])


class PostureCore:
    """N BrakePosture-v0 episodes: the trials of all stepped rows run in one compiled, GIL-free
    call of :func:`~brake_env.simulator.batch.trial_rows` spread over the CPU cores, the same
    kernel as :func:`~brake_env.simulator.trial.simulate_trial`."""

    def __init__(self, num_envs: int, params: ModelParams | None = None,
                 pulse: CrashPulse | None = None, config: PostureConfig | None = None,
                 num_threads: int | None = None):
        self.n = n = whole_number("num_envs", num_envs, 1, MAX_NUM_ENVS)
        self.config = cfg = config if config is not None else PostureConfig()
        self.scenario = sc = Scenario(params, pulse, cfg)
        self.raw_stimulation = cfg.raw_stimulation
        self.weights = reward_weights(cfg.weights, sc.body_weight)
        self.runner = ThreadRunner(num_threads, chunks_per_thread=None)
        self.observation_space = spaces.Box(np.zeros(3, np.float32),
                                            OBSERVATION_HIGH.astype(np.float32), dtype=np.float32)
        self.action_space = action_space(self.raw_stimulation)
        self.obs = np.zeros((n, 3), dtype=np.float32)
        self.pulse_table = PulseTable(n, len(sc.setup.pulse_samples))
        self.trials = allocate_trials(n, self.pulse_table.samples)
        self.trials.pulse_index[:] = np.arange(n)
        self.target = np.zeros(n)
        self.contexts: list[Context | None] = [None] * n
        self.stimulation = np.zeros((n, N_MUSCLES))
        self.rew = np.zeros(n)
        self.terms = np.zeros((n, len(POSTURE_TERMS)))

    @property
    def protocol(self) -> Any:
        return self.scenario.setup.protocol

    def reset_row(self, i: int, rng: np.random.Generator, options: dict[str, Any] | None
                  ) -> None:
        options = check_reset_options(options, CONTEXT_OPTIONS, PostureConfig.ENV_ID)
        ctx = self.scenario.draw(rng, options)
        samples, duration = self.scenario.pulse_samples(ctx)
        self.pulse_table.set(i, samples)
        self.trials = self.trials._replace(pulses=self.pulse_table.samples,
                                           pulse_length=self.pulse_table.length)
        self.trials.t_end[i] = crash_end_time(self.protocol.t_impact, duration,
                                              self.protocol.crash_margin)
        self.target[i] = ctx.target_pedal_force
        self.contexts[i] = ctx = self.scenario.described(ctx, duration)
        raw = np.array([ctx.target_pedal_force, ctx.delta_v, duration]) * OBSERVATION_SCALE
        self.obs[i] = np.clip(raw, 0.0, OBSERVATION_HIGH).astype(np.float32)

    def step_rows(self, rows: np.ndarray, stimulation: np.ndarray) -> None:
        """Run the braking trial and the crash of the given rows (stimulation (N, 6))."""
        setup = self.scenario.setup
        t = self.trials
        self.stimulation[rows] = stimulation[rows]
        t.stimulation[rows] = np.maximum(stimulation[rows], self.scenario.u_min)
        self.runner.run(trial_rows, rows, t, setup.seated, setup.model, setup.protocol,
                        CRASH_ALWAYS)
        posture_rewards(rows, t.peaks, t.impact_diagnostics, t.braking_status, t.crash_status,
                        self.target, self.weights, setup.protocol, self.terms, self.rew)

    def unstable(self, i: int) -> bool:
        t = self.trials
        return bool(t.braking_status[i] != STATUS_OK or t.crash_status[i] != STATUS_OK)

    def pre_impact(self, i: int) -> dict[str, Any] | None:
        t = self.trials
        if t.braking_status[i] != STATUS_OK:
            return None
        return pre_impact_variables(t.impact_diagnostics[i], t.impact_state[i], self.protocol)

    def info_reset(self, i: int) -> dict[str, Any]:
        ctx = self.contexts[i]
        return {"target_pedal_force": float(ctx.target_pedal_force),
                "delta_v": float(ctx.delta_v), "pulse_duration": float(ctx.pulse_duration)}

    def info_row(self, i: int) -> dict[str, Any]:
        info = {f"reward_{name}": float(self.terms[i, k]) for k, name in enumerate(POSTURE_TERMS)}
        info.update(self.info_reset(i))
        pre = self.pre_impact(i)
        if pre is not None:
            for name, value in pre.items():
                info[f"pre_impact_{name}"] = value
        crashed = not self.unstable(i)
        for k, name in enumerate(PEAK_NAMES):
            info[f"peak_{name}"] = float(self.trials.peaks[i, k]) if crashed else 0.0
        info["unstable"] = self.unstable(i)
        info["summary"] = self.summary(i)
        return info

    def status(self, i: int) -> str:
        t = self.trials
        if t.braking_status[i] != STATUS_OK:
            return f"braking: {STATUS_MESSAGES[int(t.braking_status[i])]}"
        if t.crash_status[i] != STATUS_OK:
            return f"crash: {STATUS_MESSAGES[int(t.crash_status[i])]}"
        return "ok"

    def summary(self, i: int) -> dict[str, Any]:
        ctx = self.contexts[i]
        t = self.trials
        crashed = not self.unstable(i)
        extra = {"episode_return": float(self.rew[i]), "episode_length": 1,
                 "target_pedal_force": float(ctx.target_pedal_force),
                 "delta_v": float(ctx.delta_v), "pulse_duration": float(ctx.pulse_duration),
                 "belt_rest_lap": float(t.belt_state[i, 0]) if crashed else math.nan,
                 "belt_rest_shoulder": float(t.belt_state[i, 1]) if crashed else math.nan}
        return episode_summary(self.stimulation[i], self.pre_impact(i),
                               t.peaks[i] if crashed else None,
                               t.peak_times[i] if crashed else None, self.unstable(i),
                               self.status(i), extra)

    def snapshot(self, i: int, stepped: bool) -> Snapshot:
        """What a frame of row i shows: the posture at impact after a step, else the seated
        posture."""
        t = self.trials
        setup = self.scenario.setup
        if stepped and t.braking_status[i] == STATUS_OK:
            peaks = t.peaks[i] if not self.unstable(i) else np.zeros(N_PEAKS)
            return Snapshot(float(self.scenario.params.protocol.braking_duration),
                            t.impact_state[i, :N_COORDS].copy(),
                            t.impact_diagnostics[i].copy(), False, 0.0, float(self.target[i]),
                            peaks)
        _, diag, _ = evaluate(setup.seated, np.full(N_MUSCLES, self.scenario.u_min),
                              model=setup.model)
        return Snapshot(0.0, setup.seated[:N_COORDS].copy(), diag, False, -1.0,
                        float(self.target[i]), np.zeros(N_PEAKS))

    def close(self) -> None:
        self.runner.close()


class BrakePostureEnv(gym.Env):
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
    `..._knee_angle`, `..._ankle_angle` in deg, `..._hat_com_height`, `..._achilles_force` (N),
    `..._hip_seat_height` (m), `..._kinetic_energy` (J), `..._accepted`,
    `..._rejection_reasons`), the peaks (`peak_F_RF`, `peak_F_AT`, `peak_F_CF`,
    `peak_F_AJ`, `peak_dorsiflexion` and those of the kinematic checks, `peak_torso_pitch`, ...,
    `peak_knee_panel_depth`: every name of `brake_env.simulator.integrator.PEAK_NAMES`),
    `unstable` and `summary`: the fields of `TrialResult.to_row()`, the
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
    | `params` | ModelParams or dict | the version's | Model parameters (see below) |
    | `version` | str | the id's | Parameter preset: `"v0"` or `"v1"` (see below) |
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

    `version` is set by the id (`-v0`: `"v0"`, `-v1`: `"v1"`; the class alone: `"v1"`), and
    names the model defaults of `brake_env.presets.version_defaults`.  `params` as a dict of
    groups, `params={"contacts": {"friction": 0.8}}`, changes those values of the version's
    defaults and keeps every other (`brake_env.presets.version_params`); a `ModelParams` is taken
    as it is, whatever the version.

    ## Rendering
    `"rgb_array"`: the cabin, the stick figure, the belts and the force arrows at impact (after
    the step; the seated posture before it), a (480, 640, 3) uint8 array drawn with matplotlib's
    Agg canvas (headless); `"human"` shows it in a matplotlib window.

    ## Vectorized environment
    `gym.make_vec("BrakePosture-v0", num_envs=N, vectorization_mode="vector_entry_point")` runs
    the trials of all N environments in two compiled calls over the CPU cores.

    ## Version History
    * v0: Initial version (Hardin et al. 2004 protocol; brake-env 0.1, unreleased).  Its numbers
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

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 1}

    def __init__(self, params: ModelParams | Mapping[str, Any] | None = None,
                 pulse: CrashPulse | None = None, render_mode: str | None = None,
                 num_threads: int | None = 1, config: PostureConfig | None = None,
                 version: str = CURRENT_VERSION, **options: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or "
                             f"None, got {render_mode!r}")
        self.render_mode = render_mode
        self.version = version
        self.config = PostureConfig.from_options(config, **options)
        self.core = PostureCore(1, version_params(version, params), pulse, self.config,
                                num_threads)
        self.observation_space = self.core.observation_space
        self.action_space = self.core.action_space
        self.observation_names = OBSERVATION_NAMES
        self._rows = np.zeros(1, dtype=np.int64)
        self._stim = np.zeros((1, N_MUSCLES))
        self._frames = FrameRecorder(self.params, human=render_mode == "human",
                                     title=f"BrakePosture-{version}")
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
        self._stim[0] = to_stimulation(action, self.core.raw_stimulation)
        self.core.step_rows(self._rows, self._stim)
        self._stepped = True
        self._needs_reset = True
        if self.render_mode == "human":
            self.render()
        return (self.core.obs[0].copy(), float(self.core.rew[0]), True, False,
                self.core.info_row(0))

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to "
                            "gym.make('BrakePosture-v0', render_mode='rgb_array')")
            return None
        frame = self._frames.draw(self.core.snapshot(0, self._stepped),
                                  show=self.render_mode == "human")
        return None if self.render_mode == "human" else frame

    def close(self) -> None:
        self._frames.close()
        self.core.close()


__all__ = ["BrakePostureEnv", "PostureCore"]
