"""Animations of results: the robot moving along a trajectory, a plan or a closed-loop run.

:func:`animate` writes a GIF (through Pillow, which matplotlib depends on) or an MP4 (through
``ffmpeg`` on PATH). matplotlib is imported only when an animation is made, so ``import
omnictrl`` stays light.

Each frame shows the footprint with its wheels, each wheel coloured by its signed speed and
carrying an arrow along its drive direction proportional to that speed, the heading, the
reference (a plan's nodes, a closed loop's reference) and the path travelled so far,
obstacles with their clearance circles (plans), a time stamp, and a side panel of the wheel
speeds against their limit.

Speed: the static parts (reference, obstacles, axes, legend) are drawn once; every frame only
restores that background and redraws the moving artists (blitting), and frames go straight to
the encoder. Frames are sampled at ``fps`` in animation time, ``speed`` seconds of the result
per second of animation, with the states interpolated linearly between samples.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import validation as V
from .closedloop import ClosedLoopResult
from .errors import ConfigError, OmniCtrlError
from .fileio import atomic_path
from .geometry import footprint_radius
from .params import RobotParams
from .planning.solve import PlanResult
from .trajectory import RESULT_KIND_KEY, Trajectory, read_npz

__all__ = ["animate", "load_result", "output_format", "frame_count", "FORMATS", "DEFAULT_FPS", "MAX_FRAMES"]

log = logging.getLogger(__name__)

#: File suffixes :func:`animate` writes.
FORMATS = (".gif", ".mp4")
#: Frames per second of animation time; 12.5 fps is an exact GIF delay (80 ms = 8 centiseconds).
DEFAULT_FPS = 12.5
#: Most frames one animation may have (a long run: raise ``speed`` or lower ``fps``).
MAX_FRAMES = 5000
#: Figure size (inches) and resolution (dpi): 640 x 480 pixels, even for the video encoder.
_FIGSIZE, _DPI = (8.0, 6.0), 80
#: Colour map of the signed wheel speed (blue backwards, red forwards, white at rest).
_CMAP = "coolwarm"


def frame_count(duration: float, *, fps: float = DEFAULT_FPS, speed: float = 1.0) -> int:
    """Number of frames :func:`animate` writes for a result lasting ``duration`` seconds.

    ``ceil(duration * fps / speed) + 1``: evenly spaced frames from the first to the last sample,
    about ``1 / fps`` of animation time apart.
    """
    return int(math.ceil(duration * fps / speed - 1e-9)) + 1


@dataclass(frozen=True)
class _Scene:
    """What a result puts on screen, independent of its type."""

    kind: str
    title: str
    t: np.ndarray  # (K+1,) s: the motion
    x: np.ndarray  # (K+1, 6)
    omega: np.ndarray  # (K+1, n) rad/s
    reference: np.ndarray | None  # (M, >= 2) path, or None
    reference_label: str
    reference_t: np.ndarray | None  # times of the reference samples (a moving target), or None
    obstacles: tuple  # ((x, y, r), ...)
    clearance: float  # robot radius + margin (m): the centre keeps this far from an obstacle edge
    omega_max: float
    goal: np.ndarray | None
    error: np.ndarray | None = None  # (K+1,) m: distance from the reference (closed loop), or None
    moving: tuple = ()  # circles that move (MovingObstacle, PathObstacle): drawn where they are at each frame
    walls: tuple = ()  # ((nx, ny, offset), ...): the free side is n . p >= offset


def _split_obstacles(obstacles) -> tuple[tuple, tuple, tuple]:
    """NMPC obstacles as the scene's static circles ``(x, y, r)``, moving circles and walls."""
    from .obstacles import MovingObstacle, Wall, as_obstacle

    static, moving, walls = [], [], []
    for o in (as_obstacle(v, f"obstacles[{i}]") for i, v in enumerate(obstacles)):
        if isinstance(o, Wall):
            walls.append((o.nx, o.ny, o.offset))
        elif isinstance(o, MovingObstacle) and o.vx == 0.0 and o.vy == 0.0:
            static.append((o.x, o.y, o.radius))
        else:
            moving.append(o)
    return tuple(static), tuple(moving), tuple(walls)


def _scene(result: object, params: RobotParams, obstacles=None) -> _Scene:
    lim = params.limits
    if isinstance(result, PlanResult):
        tr = result.trajectory
        pb = result.problem
        motion = tr
        replay = result.verification.replay if result.verification is not None else None
        if replay is not None:
            motion = replay  # the plant driven by the planned torques, 1 ms steps
        rr = footprint_radius(params) if pb.robot_radius is None else float(pb.robot_radius)
        lims = pb.limits or lim
        title = f"plan ({pb.objective.value}): {result.status.value}, T = {result.T:.3g} s, N = {pb.N}"
        return _Scene(
            "plan", title, motion.t, motion.x, motion.omega, tr.x[:, :2], "planned path (nodes)", None,
            tuple((o.x, o.y, o.radius) for o in pb.obstacles), rr + pb.margin, lims.omega_max, np.asarray(pb.goal[:3]),
        )
    if isinstance(result, ClosedLoopResult):
        tr = result.trajectory
        rmse = float(np.sqrt(np.mean(result.position_error**2)))
        name = result.name or tr.name or "closed loop"
        title = f"{name}: position RMSE {rmse * 1e3:.3g} mm, {sum(s != 'ok' for s in result.status)} fallbacks"
        static, moving, walls = _split_obstacles(obstacles if obstacles is not None else result.obstacles)
        if result.clearance is not None and len(result.clearance):
            title += f", least clearance {float(np.min(result.clearance)) * 1e3:.3g} mm"
        return _Scene(
            "closed loop", title, tr.t, tr.x, tr.omega, np.asarray(result.reference), "reference", tr.t,
            static, footprint_radius(params), float(result.limits_omega), None, result.position_error, moving, walls,
        )
    if isinstance(result, Trajectory):
        title = f"{result.name or 'trajectory'}: T = {result.T:.3g} s"
        return _Scene("trajectory", title, result.t, result.x, result.omega, result.x[:, :2], "whole path", None, (), 0.0, lim.omega_max, None)
    raise ConfigError.field("result", type(result).__name__, "a Trajectory, PlanResult or ClosedLoopResult")


def output_format(path: str | os.PathLike, *, name: str = "path") -> str:
    """The format :func:`animate` writes to ``path``: ``".gif"``, or ``".mp4"`` when ``ffmpeg``
    is on PATH; a ConfigError naming ``name`` otherwise (for ``.mp4`` without ffmpeg it names the
    GIF alternative)."""
    if not isinstance(path, (str, os.PathLike)) or str(path) == "":
        raise ConfigError.field(name, V.shown(path), "a file path ending in .gif or .mp4")
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ConfigError.field(name, str(path), "a file name ending in .gif or .mp4")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise ConfigError.field(name, str(path), "a .gif file: writing .mp4 needs ffmpeg on PATH and none was found")
    return suffix


def load_result(path: str | os.PathLike, *, name: str = "path") -> Trajectory | PlanResult | ClosedLoopResult:
    """Read a saved result, whichever type: a ``.npz`` written by ``to_npz`` of a
    :class:`Trajectory`, :class:`PlanResult` or :class:`ClosedLoopResult`, or a trajectory
    ``.csv`` written by :meth:`Trajectory.to_csv`.

    Raises
    ------
    ConfigError
        A missing or unreadable file, another suffix, or a file omnictrl did not write.
    """
    if not isinstance(path, (str, os.PathLike)) or str(path) == "":
        raise ConfigError.field(name, V.shown(path), "the path of a result .npz or a trajectory .csv")
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".csv":
        return Trajectory.from_csv(p)
    if suffix != ".npz":
        raise ConfigError.field(name, str(p), "a result .npz (to_npz of a Trajectory, PlanResult or ClosedLoopResult) or a trajectory .csv")
    d = read_npz(p, name=name)
    kind = str(d[RESULT_KIND_KEY]) if RESULT_KIND_KEY in d and d[RESULT_KIND_KEY].dtype.kind == "U" else None
    if kind == "PlanResult":
        return PlanResult.from_npz(p)
    if kind == "ClosedLoopResult":
        return ClosedLoopResult.from_npz(p)
    if kind is None and {"t", "x", "u", "omega"} <= set(d):
        return Trajectory(t=d["t"], x=d["x"], u=d["u"], omega=d["omega"], name=str(d["name"]) if "name" in d else p.stem)
    found = f"result type {kind!r}" if kind else f"arrays {sorted(d)[:6]}"
    raise ConfigError.field(name, str(p), f"an omnictrl result .npz (Trajectory, PlanResult or ClosedLoopResult .to_npz); it holds {found}")


def _interp(t: np.ndarray, tq: np.ndarray, a: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(tq, t, a[:, j]) for j in range(a.shape[1])])


def animate(
    result: Trajectory | PlanResult | ClosedLoopResult,
    path: str | os.PathLike,
    *,
    params: RobotParams | None = None,
    fps: float = DEFAULT_FPS,
    speed: float = 1.0,
    obstacles=None,
) -> Path:
    """Write an animation of ``result`` to ``path`` (``.gif`` or ``.mp4``), atomically.

    Parameters
    ----------
    result : Trajectory, PlanResult or ClosedLoopResult
        A plan shows its fine replay (when verified) moving along the planned nodes, with its
        obstacles and clearance circles (obstacle radius + robot radius + margin: where the
        centre may not go); a closed loop shows the reference, the moving reference point and
        the plant; a trajectory its whole path.
    path : str or path-like
        ``.gif`` (Pillow) or ``.mp4`` (needs ``ffmpeg`` on PATH; else a ConfigError naming the
        GIF alternative, raised before any drawing).
    params : RobotParams, optional
        The robot drawn (footprint, wheel layout, limits); default ``RobotParams()``. Its
        number of wheels must match the result's.
    fps : float
        Frames per second of the animation (1 to 60).
    speed : float
        Seconds of the result per second of animation (1: real time).
    obstacles : sequence, optional
        A closed loop's obstacles (:mod:`omnictrl.obstacles`; default the result's own,
        ``ClosedLoopResult.obstacles``): circles with the footprint's clearance ring, moving ones
        where they are at each frame, and walls.

    Returns
    -------
    Path
        ``path``. The number of frames is :func:`frame_count` of the result's duration.

    Raises
    ------
    ConfigError
        A bad suffix, no ffmpeg for ``.mp4``, a wheel-count mismatch, too many frames.
    """
    suffix = output_format(path)
    ffmpeg = shutil.which("ffmpeg") if suffix == ".mp4" else None
    target = V.output_file("path", path)
    params = RobotParams() if params is None else params
    if not isinstance(params, RobotParams):
        raise ConfigError.field("params", type(params).__name__, "a RobotParams or None")
    fps = V.in_range("fps", fps, 1.0, 60.0, unit="frames per second")
    speed = V.positive("speed", speed, unit="seconds of the result per second of animation")
    scene = _scene(result, params, obstacles)
    n = scene.omega.shape[1]
    if n != params.n_wheels:
        raise ConfigError.field(
            "params", f"a robot with {params.n_wheels} wheels", f"a RobotParams with the result's {n} wheels (params=...; on the command line --params robot.toml or --preset NAME)"
        )
    duration = float(scene.t[-1] - scene.t[0])
    nf = frame_count(duration, fps=fps, speed=speed)
    if nf > MAX_FRAMES:
        raise ConfigError.field("speed", speed, f"at least {duration * fps / (MAX_FRAMES - 1):.3g} for this {duration:.4g} s result at {fps:g} fps (at most {MAX_FRAMES} frames)")
    tq = np.linspace(scene.t[0], scene.t[-1], nf) if nf > 1 else scene.t[:1]
    frames = _Renderer(scene, params).frames(tq)
    with atomic_path(target) as tmp:
        if suffix == ".gif":
            _write_gif(tmp, frames, fps)
        else:
            _write_mp4(tmp, frames, fps, ffmpeg)
    log.info("wrote %s: %d frames at %g fps", target, nf, fps)
    return target


class _Renderer:
    """A figure drawn once, then updated frame by frame (blitting)."""

    def __init__(self, scene: _Scene, params: RobotParams) -> None:
        import matplotlib
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.colors import Normalize
        from matplotlib.figure import Figure

        self.scene, self.params = scene, params
        self.rb = footprint_radius(params)
        # Fixed positions (figure fractions), not a layout engine: a layout would cost a full
        # draw and could move the axes once the limits are set; these leave room for the tick
        # labels, the title and the legend at 640 x 480 pixels.
        fig = Figure(figsize=_FIGSIZE, dpi=_DPI)
        self.canvas = FigureCanvasAgg(fig)
        self.fig = fig
        self.ax = fig.add_axes((0.095, 0.175, 0.655, 0.765))
        self.axw = fig.add_axes((0.785, 0.175, 0.115, 0.765))
        peak = float(np.abs(scene.omega).max()) if scene.omega.size else 0.0
        lim = scene.omega_max
        self.scale = max(lim if math.isfinite(lim) else 0.0, peak, 1e-9)
        self.norm = Normalize(-self.scale, self.scale)
        self.cmap = matplotlib.colormaps[_CMAP]
        handles = self._draw_static()
        self._add_moving(handles)
        self._add_stamp_and_legend(handles)
        self._draw_wheel_panel()
        self._draw_background()

    def _draw_static(self) -> list:
        """The parts drawn once: reference, obstacles with their clearance, goal, axes labels
        and title. Returns the legend handles so far."""
        from matplotlib.lines import Line2D
        from matplotlib.patches import Circle

        scene, ax = self.scene, self.ax
        handles = []
        if scene.reference is not None:
            (h,) = ax.plot(scene.reference[:, 0], scene.reference[:, 1], "--", color="0.45", lw=1.2, label=scene.reference_label)
            handles.append(h)
        for ox, oy, r in scene.obstacles:
            ax.add_patch(Circle((ox, oy), r, fc="0.6", ec="0.3", lw=1.0))
            ax.add_patch(Circle((ox, oy), r + scene.clearance, fill=False, ec="C3", ls=":", lw=1.2))
        if scene.obstacles or scene.moving:
            handles.append(Line2D([], [], marker="o", ls="", mfc="0.6", mec="0.3", ms=10, label="obstacle" + (" (some moving)" if scene.moving else "")))
            handles.append(Line2D([], [], color="C3", ls=":", label=f"clearance: obstacle + {scene.clearance:.3g} m"))
        for i, (nx, ny, off) in enumerate(scene.walls):
            d, p0 = np.array([-ny, nx]), np.array([nx, ny]) * off
            line = p0 + np.array([-1e3, 1e3])[:, None] * d
            (h,) = ax.plot(line[:, 0], line[:, 1], color="k", lw=2.5, label="wall" if i == 0 else None)
            if i == 0:
                handles.append(h)
        if scene.goal is not None:
            (h,) = ax.plot(*scene.goal[:2], marker="*", color="C2", ms=12, ls="", label="goal")
            handles.append(h)
        ax.set_xlabel("X [m]")
        ax.set_ylabel("Y [m]")
        ax.grid(True, alpha=0.3)
        ax.set_title(scene.title, fontsize=10)
        return handles

    def _add_moving(self, handles: list) -> None:
        """The artists redrawn every frame: path so far, target point, footprint, wheels,
        heading, speed arrows; their legend entries go into ``handles``."""
        from matplotlib.collections import PolyCollection
        from matplotlib.lines import Line2D
        from matplotlib.patches import Circle

        scene, ax, n = self.scene, self.ax, self.params.n_wheels
        (self.travel,) = ax.plot([], [], "-", color="C0", lw=1.8, label="travelled", animated=True)
        handles.insert(1 if scene.reference is not None else 0, self.travel)
        self.target = None
        if scene.reference_t is not None:
            (self.target,) = ax.plot([], [], "x", color="k", ms=7, mew=1.5, label="reference now", animated=True)
            handles.append(self.target)
        self.body = Circle((0, 0), self.rb, fc="C0", alpha=0.15, ec="C0", lw=1.5, animated=True)
        ax.add_patch(self.body)
        self.movers = []
        for o in scene.moving:
            disc = Circle((0, 0), o.radius, fc="0.6", ec="0.3", lw=1.0, animated=True)
            ring = Circle((0, 0), o.radius + scene.clearance, fill=False, ec="C3", ls=":", lw=1.2, animated=True)
            ax.add_patch(disc)
            ax.add_patch(ring)
            self.movers.append((o, disc, ring))
        self.wheels = PolyCollection([np.zeros((4, 2))] * n, closed=True, edgecolors="k", linewidths=0.6, animated=True)
        ax.add_collection(self.wheels, autolim=False)
        (self.heading,) = ax.plot([], [], "-", color="C0", lw=2.0, animated=True)
        # A mecanum wheel's rollers: three strokes along their axes (none for omni-wheels).
        from matplotlib.collections import LineCollection

        self.mecanum = [i for i, w in enumerate(self.params.wheels) if w.roller != 0.0]
        self.rollers = LineCollection([np.zeros((2, 2))] * (3 * len(self.mecanum)), colors="k", linewidths=0.6, animated=True)
        ax.add_collection(self.rollers, autolim=False)
        self.arrows = ax.quiver(np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), angles="xy", scale_units="xy", scale=1.0, color="k", width=0.004, animated=True)
        handles.append(Line2D([], [], marker=r"$\rightarrow$", ls="", color="k", ms=12, label="wheel speed (arrow, colour)"))

    def _add_stamp_and_legend(self, handles: list) -> None:
        """The time stamp's box and font, and the figure's legend of ``handles``."""
        from matplotlib.font_manager import FontProperties, findfont
        from PIL import ImageFont

        scene = self.scene
        # The time stamp: a static box with a blank of the right width; the digits are drawn by
        # Pillow onto each frame (a matplotlib text costs ~5 ms a frame, Pillow's ~0.1 ms).
        widest = None if scene.error is None else float(np.max(scene.error))
        self.stamp_box = self.ax.text(0.02, 0.97, self._stamp(max(abs(scene.t[0]), abs(scene.t[-1])), widest), transform=self.ax.transAxes, va="top",
                                      ha="left", fontsize=10, family="monospace", color="white", bbox=dict(boxstyle="round", fc="white", ec="0.7"))
        self.font = ImageFont.truetype(findfont(FontProperties(family="monospace")), size=int(round(10 * _DPI / 72)))
        self.fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.0), ncols=min(len(handles), 4), fontsize=8, frameon=False)

    def _draw_wheel_panel(self) -> None:
        """The side panel of the wheel speeds (rad/s): bars per wheel against the limit."""
        from matplotlib.collections import PolyCollection

        axw, n, lim = self.axw, self.params.n_wheels, self.scene.omega_max
        xs = np.arange(1, n + 1)
        self.bar_x = xs
        self.bars = PolyCollection([np.zeros((4, 2))] * n, closed=True, edgecolors="k", linewidths=0.5, animated=True)
        axw.add_collection(self.bars, autolim=False)
        if math.isfinite(lim):
            for sgn in (1, -1):
                axw.axhline(sgn * lim, color="C3", ls="--", lw=1.0)
            axw.text(0.45, lim, f"limit \u00b1{lim:g}", color="C3", fontsize=7, va="bottom", ha="left")
        axw.axhline(0.0, color="k", lw=0.6)
        axw.set_xlim(0.4, n + 0.6)
        axw.set_ylim(-1.12 * self.scale, 1.12 * self.scale)
        axw.set_xticks(xs, [str(i) for i in xs])
        axw.set_xlabel("wheel")
        axw.set_ylabel("wheel speed [rad/s]")
        axw.yaxis.set_label_position("right")
        axw.yaxis.tick_right()
        axw.grid(True, axis="y", alpha=0.3)

    def _draw_background(self) -> None:
        """Set the view, draw the static figure once and keep it as the frames' background."""
        scene = self.scene
        # Limits: everything that moves or is drawn, then widened to the axes' own shape so that
        # X and Y have one scale (set by hand: "datalim" aspect warns on fixed limits).
        pts = [scene.x[:, :2]] + ([scene.reference[:, :2]] if scene.reference is not None else [])
        pts += [np.array([[ox - r - scene.clearance, oy - r - scene.clearance], [ox + r + scene.clearance, oy + r + scene.clearance]]) for ox, oy, r in scene.obstacles]
        for o in scene.moving:  # where each moving circle is while the motion lasts
            c = o.centre(np.linspace(scene.t[0], scene.t[-1], 50))
            pts += [c - o.radius - scene.clearance, c + o.radius + scene.clearance]
        allp = np.vstack(pts)
        self._lo, self._hi = allp.min(axis=0) - 1.3 * self.rb, allp.max(axis=0) + 1.3 * self.rb
        self._equal_limits()
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(self.fig.bbox)
        bb = self.stamp_box.get_window_extent(self.canvas.get_renderer())
        self.stamp_xy = (bb.x0, self.canvas.get_width_height()[1] - bb.y1)
        self.moving = [a for _, disc, ring in self.movers for a in (disc, ring)]
        self.moving += [self.travel, self.body, self.wheels, self.rollers, self.heading, self.arrows, self.bars]
        if self.target is not None:
            self.moving.insert(1, self.target)

    @staticmethod
    def _stamp(t: float, error: float | None = None) -> str:
        return f"t = {t:.2f} s" if error is None else f"t = {t:.2f} s, error {error * 1e3:.2f} mm"

    def _equal_limits(self) -> None:
        bb = self.ax.get_window_extent()
        (x0, y0), (x1, y1) = self._lo, self._hi
        want = bb.height / bb.width  # data height per data width at one scale
        w, h = x1 - x0, y1 - y0
        if h / w < want:
            cy, h = (y0 + y1) / 2, w * want
            y0, y1 = cy - h / 2, cy + h / 2
        else:
            cx, w = (x0 + x1) / 2, h / want
            x0, x1 = cx - w / 2, cx + w / 2
        self.ax.set_xlim(x0, x1)
        self.ax.set_ylim(y0, y1)

    def _pose(self, q: np.ndarray, om: np.ndarray, colours: np.ndarray, path: np.ndarray) -> None:
        X, Y, phi = q
        p = self.params
        self.travel.set_data(path[:, 0], path[:, 1])
        self.body.center = (X, Y)
        self.heading.set_data([X, X + self.rb * math.cos(phi)], [Y, Y + self.rb * math.sin(phi)])
        pos = np.array([w.position for w in p.wheels]) + phi
        drv = np.array([w.drive for w in p.wheels]) + phi
        dist = np.array([w.distance for w in p.wheels])
        c = np.column_stack([X + dist * np.cos(pos), Y + dist * np.sin(pos)])
        d = np.column_stack([np.cos(drv), np.sin(drv)])
        nrm = np.column_stack([-d[:, 1], d[:, 0]])
        hl, hw = p.r, 0.3 * p.r
        quads = np.stack([c + hl * d + hw * nrm, c - hl * d + hw * nrm, c - hl * d - hw * nrm, c + hl * d - hw * nrm], axis=1)
        self.wheels.set_verts(quads)
        self.wheels.set_facecolors(colours)
        if self.mecanum:
            segs = []
            for i in self.mecanum:
                g = p.wheels[i].roller
                e = np.array([math.cos(drv[i] + g), math.sin(drv[i] + g)]) * 0.3 * p.r / max(abs(math.cos(g)), 0.3)
                for off in (-0.6, 0.0, 0.6):
                    cc = c[i] + off * hl * d[i]
                    segs.append([cc - e, cc + e])
            self.rollers.set_segments(segs)
        vec = d * (om / self.scale * self.rb)[:, None]
        self.arrows.set_offsets(c)
        self.arrows.set_UVC(vec[:, 0], vec[:, 1])
        x = self.bar_x
        self.bars.set_verts([[(xi - 0.35, 0.0), (xi + 0.35, 0.0), (xi + 0.35, oi), (xi - 0.35, oi)] for xi, oi in zip(x, om)])
        self.bars.set_facecolors(colours)

    def frames(self, tq: np.ndarray):
        """Yield each frame, at the times ``tq`` (s), as an RGB ``PIL.Image``."""
        from PIL import Image, ImageDraw

        sc = self.scene
        xq = _interp(sc.t, tq, sc.x[:, :3])
        oq = _interp(sc.t, tq, sc.omega)
        colours = self.cmap(self.norm(oq))  # (frames, n, 4)
        ref_now = _interp(sc.reference_t, tq, sc.reference[:, :2]) if self.target is not None else None
        err = None if sc.error is None else np.interp(tq, sc.t, sc.error)
        # The travelled path: the motion's own samples up to each frame, then the frame's pose.
        idx = np.searchsorted(sc.t, tq, side="right")
        w, h = self.canvas.get_width_height()
        for k, t in enumerate(tq):
            self.canvas.restore_region(self.background)
            self._pose(xq[k], oq[k], colours[k], np.vstack([sc.x[: idx[k], :2], xq[k : k + 1, :2]]))
            if ref_now is not None:
                self.target.set_data([ref_now[k, 0]], [ref_now[k, 1]])
            for o, disc, ring in self.movers:
                disc.center = ring.center = tuple(o.centre(np.array([t]))[0])
            for a in self.moving:
                self.fig.draw_artist(a)
            img = Image.frombuffer("RGBA", (w, h), self.canvas.buffer_rgba(), "raw", "RGBA", 0, 1).convert("RGB")
            ImageDraw.Draw(img).text(self.stamp_xy, self._stamp(float(t), None if err is None else float(err[k])), fill=(0, 0, 0), font=self.font)
            yield img


def _write_gif(path: Path, frames, fps: float) -> None:
    import matplotlib
    from PIL import Image

    frames = iter(frames)
    first = next(frames)
    # One palette for the whole animation, from the first frame and the wheel colour map, so
    # colours do not flicker and each frame is a fast nearest-colour lookup.
    strip = (matplotlib.colormaps[_CMAP](np.linspace(0, 1, 64))[:, :3] * 255).astype(np.uint8)
    seed = np.vstack([np.asarray(first), np.repeat(np.repeat(strip[None], 8, axis=0), first.width // 64 + 1, axis=1)[:, : first.width]])
    pal = Image.fromarray(seed).quantize(colors=255, method=Image.Quantize.MEDIANCUT)
    imgs = [first.quantize(palette=pal, dither=Image.Dither.NONE)]
    imgs += [f.quantize(palette=pal, dither=Image.Dither.NONE) for f in frames]
    imgs[0].save(path, format="GIF", save_all=True, append_images=imgs[1:], duration=int(round(1000 / fps)), loop=0, optimize=False, disposal=1)


def _write_mp4(path: Path, frames, fps: float, ffmpeg: str) -> None:
    frames = iter(frames)
    first = next(frames)
    w, h = first.size
    cmd = [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", f"{fps:g}", "-i", "-",
           "-pix_fmt", "yuv420p", "-f", "mp4", str(path)]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        proc.stdin.write(first.tobytes())
        for f in frames:
            proc.stdin.write(f.tobytes())
        proc.stdin.close()
    except BrokenPipeError:
        pass
    err = proc.stderr.read().decode("utf-8", "replace")
    if proc.wait() != 0:
        last = err.strip().splitlines()[-1] if err.strip() else f"exit status {proc.returncode}"
        raise OmniCtrlError(f"ffmpeg failed to write the .mp4: {last}; write a .gif instead")
