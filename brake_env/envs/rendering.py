"""Rendering of the environments with matplotlib (Agg canvas: no OpenGL, works headless).

A frame shows the cabin, the stick figure (right leg dark, left leg light), the belts (drawn
thick and coloured once the retractors have locked, thickness ~ tension) and force arrows on the
right foot: the pedal (toepan) force, the Achilles tendon force along the shank and the ankle
joint force the shank exerts on the foot.  A text panel gives the time, the phase and the forces.

:class:`SlowMotionRecordVideo` is Gymnasium's ``RecordVideo`` that keeps every frame of an
``"rgb_array_list"`` environment, so the crash (several frames per control step) plays in slow
motion.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from gymnasium.wrappers import RecordVideo

from brake_env.params import ModelParams
from brake_env.simulator.derivative import (
    D_BF,
    D_F_AJ,
    D_F_AT,
    D_F_CF,
    D_JOINT_X,
    D_JOINT_Y,
    D_LAP,
    D_PEDAL_X,
    D_PEDAL_Y,
    D_SHANK_UX,
    D_SHANK_UY,
)

FRAME_SIZE = (640, 480)
"""Width, height (pixels) of a frame."""
ARROW_M_PER_N = 0.05 / 1000.0
"""Arrow length per force (m per N): 5 cm per kN."""
VIEW = (-1.25, 0.45, -0.12, 1.15)
"""x_min, x_max, y_min, y_max of the view (m, vehicle frame)."""


class Snapshot(NamedTuple):
    """What a frame shows: time since braking onset (s), q (9,), diagnostics, crash started,
    time since impact (s, negative before), target pedal force (N), running peaks (5,)."""

    time: float
    q: np.ndarray
    diag: np.ndarray
    crash: bool
    since_impact: float
    target: float
    peaks: np.ndarray


class Renderer:
    """Draws :class:`Snapshot` objects into RGB arrays (and, when ``human``, a window)."""

    def __init__(self, params: ModelParams | None = None, human: bool = False,
                 title: str = "brake-env"):
        self.params = params or ModelParams()
        self.human = human
        self.title = title
        self._fig = None
        self._window = None

    def _figure(self) -> Any:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        if self._fig is None:
            dpi = 100
            self._fig = Figure(figsize=(FRAME_SIZE[0] / dpi, FRAME_SIZE[1] / dpi), dpi=dpi)
            FigureCanvasAgg(self._fig)
        return self._fig

    def draw(self, snap: Snapshot, show: bool = False) -> np.ndarray:
        """Render a snapshot; returns the (480, 640, 3) uint8 frame."""
        from brake_env.model.body import segment_points
        from brake_env.plotting import draw_belts, draw_cabin, draw_posture

        fig = self._figure()
        fig.clear()
        ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
        ax.set_xlim(VIEW[0], VIEW[1])
        ax.set_ylim(VIEW[2], VIEW[3])
        ax.set_aspect("equal", adjustable="box")
        ax.set_axis_off()
        fig.patch.set_facecolor("white")
        p = self.params
        q = np.asarray(snap.q, dtype=np.float64)
        d = snap.diag
        draw_cabin(ax, p, label=False)
        if np.all(np.isfinite(q)):
            color = "tab:red" if snap.crash else "tab:blue"
            draw_posture(ax, q, p, color=color)
            if snap.crash:
                for k, artist in enumerate(draw_belts(ax, q, p)):
                    tension = d[D_LAP + k] if np.isfinite(d[D_LAP + k]) else 0.0
                    artist.set_linewidth(1.5 + 4.0 * min(tension / 10000.0, 1.0))
            else:
                for artist in draw_belts(ax, q, p, color="0.75", linestyle=":"):
                    artist.set_linewidth(1.0)
            pts = segment_points(q, p)
            foot = 0.5 * (pts["heel_r"] + pts["toe_r"])
            self._arrow(ax, foot, d[D_PEDAL_X], d[D_PEDAL_Y], "tab:blue")
            ux, uy = d[D_SHANK_UX], d[D_SHANK_UY]
            self._arrow(ax, pts["heel_r"], d[D_F_AT] * ux, d[D_F_AT] * uy, "tab:green")
            self._arrow(ax, pts["ankle_r"], d[D_JOINT_X], d[D_JOINT_Y], "tab:purple")
        phase = "CRASH" if snap.crash else "braking"
        lines = [f"{self.title}   t = {snap.time:6.3f} s   {phase}"]
        if snap.crash:
            lines.append(f"{1e3 * snap.since_impact:6.1f} ms after impact")
        else:
            lines.append(f"impact in {-snap.since_impact:5.2f} s" if snap.since_impact < 0
                         else "")
        lines.append(f"pedal {d[D_BF]:6.0f} N (target {snap.target:.0f} N)")
        lines.append(f"F_CF {d[D_F_CF]:6.0f} N   F_AJ {d[D_F_AJ]:6.0f} N   F_AT {d[D_F_AT]:6.0f} N")
        if snap.crash:
            lines.append(f"peaks: F_CF {snap.peaks[2]:6.0f} N   F_AJ {snap.peaks[3]:6.0f} N")
        ax.text(VIEW[1] - 0.02, VIEW[3] - 0.02, "\n".join(lines), va="top", ha="right",
                family="monospace", fontsize=8, color="0.1")
        ax.text(VIEW[1] - 0.02, VIEW[2] + 0.02,
                "arrows: pedal (blue), Achilles (green), ankle joint (purple); 5 cm/kN",
                va="bottom", ha="right", fontsize=6.5, color="0.3")
        fig.canvas.draw()
        frame = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        if show and self.human:
            self._show(frame)
        return frame

    @staticmethod
    def _arrow(ax: Any, origin: np.ndarray, fx: float, fy: float, color: str) -> None:
        if not (np.isfinite(fx) and np.isfinite(fy)) or fx * fx + fy * fy < 1.0:
            return
        dx, dy = fx * ARROW_M_PER_N, fy * ARROW_M_PER_N
        ax.annotate("", xy=(origin[0] + dx, origin[1] + dy), xytext=(origin[0], origin[1]),
                    arrowprops={"arrowstyle": "->", "color": color, "lw": 2.0}, zorder=6)

    def _show(self, frame: np.ndarray) -> None:
        """Show the frame in a pyplot window; off screen with a non-interactive backend."""
        import matplotlib
        import matplotlib.pyplot as plt
        from matplotlib.backends import BackendFilter, backend_registry

        interactive = matplotlib.get_backend().lower() in {
            b.lower() for b in backend_registry.list_builtin(BackendFilter.INTERACTIVE)}
        if not interactive:
            return
        if self._window is None:
            fig, ax = plt.subplots(figsize=(FRAME_SIZE[0] / 100, FRAME_SIZE[1] / 100))
            ax.set_axis_off()
            self._window = (fig, ax.imshow(frame))
            plt.show(block=False)
        else:
            self._window[1].set_data(frame)
        self._window[0].canvas.draw_idle()
        plt.pause(0.001)

    def close(self) -> None:
        if self._window is not None:
            import matplotlib.pyplot as plt

            plt.close(self._window[0])
            self._window = None
        self._fig = None


class SlowMotionRecordVideo(RecordVideo):
    """``gymnasium.wrappers.RecordVideo`` that records every frame an ``"rgb_array_list"``
    environment returns (the stock wrapper keeps only the last one per step).

    With ``BrakeCrash-v0`` and ``render_mode="rgb_array_list"`` each pre-impact step gives one
    frame and each crash step ``render_crash_substeps`` frames, so at the env's ``render_fps``
    the braking phase plays at 1/4 and the crash at 1/40 of real time (defaults).
    """

    def _capture_frame(self) -> None:
        assert self.recording, "Cannot capture a frame, recording wasn't started."
        frames = self.env.render()
        if isinstance(frames, list):
            self.recorded_frames += [f for f in frames if isinstance(f, np.ndarray)]
            return
        if isinstance(frames, np.ndarray):
            self.recorded_frames.append(frames)
        else:
            self.stop_recording()


MAX_PENDING_FRAMES = 2000
"""Snapshots kept between two ``render()`` calls (the oldest are dropped)."""


class FrameRecorder:
    """The rendering state of one environment: the snapshots produced since the last
    ``render()``, the last one shown, and the (lazily built) :class:`Renderer`.  Pickles
    without the renderer, which is rebuilt on the next draw."""

    def __init__(self, params: ModelParams, human: bool, title: str):
        self.params = params
        self.human = human
        self.title = title
        self.pending: list[Snapshot] = []
        self.last: Snapshot | None = None
        self._renderer: Renderer | None = None

    def restart(self, snapshots: list[Snapshot]) -> None:
        """Forget what is pending (a new episode) and add ``snapshots``."""
        self.pending = []
        self.add(snapshots)

    def add(self, snapshots: list[Snapshot]) -> None:
        self.pending.extend(snapshots)
        if len(self.pending) > MAX_PENDING_FRAMES:
            self.pending = self.pending[-MAX_PENDING_FRAMES:]
        if self.human and self.pending:
            self.draw(self.pending[-1], show=True)
            self.last = self.pending[-1]
            self.pending = []

    def draw(self, snap: Snapshot, show: bool = False) -> np.ndarray:
        if self._renderer is None:
            self._renderer = Renderer(self.params, human=self.human, title=self.title)
        return self._renderer.draw(snap, show=show)

    def take_frames(self) -> list[np.ndarray]:
        """Frames of every pending snapshot (``"rgb_array_list"``); they are then consumed."""
        frames = [self.draw(s) for s in self.pending]
        if self.pending:
            self.last = self.pending[-1]
        self.pending = []
        return frames

    def latest(self) -> Snapshot | None:
        """The newest snapshot (pending or last shown); the pending ones are consumed."""
        if self.pending:
            self.last = self.pending[-1]
            self.pending = []
        return self.last

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)


__all__ = ["FrameRecorder", "Renderer", "SlowMotionRecordVideo", "Snapshot"]
