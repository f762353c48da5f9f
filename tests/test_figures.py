"""Every figure function, rendered on small runs and checked on matplotlib's own layout.

The checks draw each figure (``fig.canvas.draw()`` on an Agg canvas, at the figure's own size)
and read back what matplotlib placed, with ``get_window_extent(renderer)``:

- no text drawn (tick labels, axis labels, titles, legend texts, annotations, colour-bar
  labels, offsets) overlaps another, and none leaves the figure;
- every legend lies outside the data area of every axes;
- every axis that shows tick labels is labelled "quantity [unit]": one unit, in brackets;
- the time stamps of the drawn footprints lie outside every footprint;
- the figure has a title (which carries the run's conditions);
- no text breaks a line between a number and its unit, or inside a unit;
- every data series has a point in its view (none lies wholly below a log axis), and no
  legend has two entries drawn alike or lies far from every panel (beside, above or below
  one, within ``NEAR`` inches);
- no legend or text (a note, an annotation) covers a data line or point;
- the data sets the scales: it spans at least ``FILL`` of its panel's height unless a labelled
  limit needs the room (a reference line or a band does not squash it), a path fills half its
  equal-aspect panel, no ``FEW`` samples alone (a stale or held one) set a scale or a colour
  scale, and no two translucent fills of different colours mostly cover one another.

"Drawn" is exact: ``Text.draw`` is wrapped while the canvas draws, so a text counts when
matplotlib drew it (a tick outside the view, an axes switched off, an empty label do not).
``test_the_checks_catch_the_old_figures`` rebuilds defects of the earlier figures and
asserts that the checks report them.
"""

from __future__ import annotations

import math
import re
import time
import warnings
from unittest import mock

import numpy as np
import pytest
from matplotlib import colors as mcolors
from matplotlib import transforms as mtransforms
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PathCollection, PolyCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Rectangle
from matplotlib.text import Text

import omnictrl as oc
from omnictrl import plotting as P
from omnictrl.geometry import footprint_radius
from omnictrl.identification.plots import plot_excitation, plot_residuals
from omnictrl.realtime import LocalIO, plot_run, plot_timing
from omnictrl.realtime import run as realtime_run
from omnictrl.realtime.io import PlantMeasurement

#: Pixels two boxes may share before they count as overlapping (anti-aliasing, rounding).
TOL = 0.5
#: "quantity [unit]": exactly one bracketed unit, at the end.
UNIT = re.compile(r"^[^\[\]]+ \[[^\[\],;]+\]$")

_DRAW = Text.draw


# ------------------------------------------------------------------------------ checks


_RENDERED: dict[int, tuple] = {}


def _render(fig: Figure):
    """Draw ``fig`` and return the texts matplotlib drew, with their boxes, and the renderer
    (drawn once per figure: the checks do not change it)."""
    key = id(fig)
    if key not in _RENDERED or _RENDERED[key][0] is not fig:
        _RENDERED[key] = (fig, *_draw(fig))
    return _RENDERED[key][1:]


def _draw(fig: Figure):
    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    drawn: list[Text] = []

    def hook(self, renderer):
        _DRAW(self, renderer)
        if self.get_visible() and self.get_text().strip():
            drawn.append(self)

    with mock.patch.object(Text, "draw", hook), warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # "constrained_layout not applied ...": a collapsed layout
        fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    seen: set[int] = set()
    out = []
    for t in drawn:
        if id(t) not in seen:
            seen.add(id(t))
            out.append((t, t.get_window_extent(renderer)))
    return out, renderer


def _name(t: Text) -> str:
    return f"{type(t).__name__} {t.get_text()!r}"


def _overlap(a, b) -> bool:
    return min(a.x1, b.x1) - max(a.x0, b.x0) > TOL and min(a.y1, b.y1) - max(a.y0, b.y0) > TOL


def text_problems(fig: Figure) -> list[str]:
    """Drawn texts that overlap one another or leave the figure."""
    texts, _ = _render(fig)
    fb = fig.bbox
    bad = []
    for t, b in texts:
        if b.x0 < fb.x0 - TOL or b.y0 < fb.y0 - TOL or b.x1 > fb.x1 + TOL or b.y1 > fb.y1 + TOL:
            bad.append(f"leaves the figure: {_name(t)} at {tuple(round(v) for v in b.extents)} of {tuple(round(v) for v in fb.extents)}")
    for i in range(len(texts)):
        for j in range(i + 1, len(texts)):
            if _overlap(texts[i][1], texts[j][1]):
                bad.append(f"overlap: {_name(texts[i][0])} and {_name(texts[j][0])}")
    return bad


def _data_axes(fig: Figure):
    return [ax for ax in fig.axes if ax.get_visible() and ax.axison and not hasattr(ax, "_colorbar")]


def legend_problems(fig: Figure) -> list[str]:
    """Legends that cover the data area of an axes."""
    _, r = _render(fig)
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None] + list(fig.legends)
    bad = []
    for lg in legends:
        lb = lg.get_window_extent(r)
        for ax in _data_axes(fig):
            if _overlap(lb, ax.get_window_extent(r)):
                bad.append(f"legend {[t.get_text() for t in lg.get_texts()][:2]} covers the axes {ax.get_ylabel()!r}")
    return bad


def label_problems(fig: Figure) -> list[str]:
    """Axes whose tick labels show but whose label is not 'quantity [one unit]'."""
    texts, _ = _render(fig)
    drawn = {id(t) for t, _ in texts}
    bad = []
    for ax in fig.axes:
        if not (ax.get_visible() and ax.axison):
            continue
        for axis, label in ((ax.xaxis, ax.get_xlabel()), (ax.yaxis, ax.get_ylabel())):
            ticks = axis.get_major_ticks() + axis.get_minor_ticks()
            if any(id(tk.label1) in drawn or id(tk.label2) in drawn for tk in ticks) and not UNIT.match(label):
                bad.append(f"axis label {label!r} (of {ax.get_title()[:40]!r}) is not 'quantity [unit]'")
    return bad


def footprint_problems(fig: Figure, params: oc.RobotParams) -> list[str]:
    """Footprint time stamps ("2.5 s") that touch a footprint, in pixels."""
    _, r = _render(fig)
    rb = footprint_radius(params)
    bad = []
    for ax in fig.axes:
        feet = [c for c in ax.patches if isinstance(c, Circle) and not c.get_fill() and math.isclose(c.radius, rb, rel_tol=1e-9)]
        for t in ax.texts:
            if not re.fullmatch(r"[\d.e+\-, ]+ s", t.get_text()):
                continue
            b = t.get_window_extent(r)
            for c in feet:
                cx, cy = ax.transData.transform(c.center)
                rad = abs(ax.transData.transform((c.center[0] + rb, c.center[1]))[0] - cx)
                gap = math.hypot(max(b.x0 - cx, 0.0, cx - b.x1), max(b.y0 - cy, 0.0, cy - b.y1))
                if gap < rad - TOL:
                    bad.append(f"time stamp {t.get_text()!r} lies on the footprint at {c.center}")
    return bad


# ------------------------------------------------------------------ the data and its scales


def _is_data(artist, ax) -> bool:
    """Drawn in the axes' data coordinates (not an axhline, axvline, axvspan or a line
    along an edge)."""
    try:
        return artist.get_visible() and artist.get_transform().contains_branch(ax.transData)
    except (ValueError, AttributeError):
        return False


def _data_lines(ax):
    return [ln for ln in ax.get_lines() if _is_data(ln, ax) and len(ln.get_xydata())]


def _line_pixels(ln) -> np.ndarray:
    """A line's vertices in pixels (the finite ones)."""
    xy = np.asarray(ln.get_transform().transform(np.asarray(ln.get_xydata(), dtype=float)), dtype=float)
    return xy[np.all(np.isfinite(xy), axis=1)]


def _inside(xy: np.ndarray, b, pad: float = 0.0) -> np.ndarray:
    return (xy[:, 0] > b.x0 + pad) & (xy[:, 0] < b.x1 - pad) & (xy[:, 1] > b.y0 + pad) & (xy[:, 1] < b.y1 - pad)


def hidden_problems(fig: Figure) -> list[str]:
    """Data series of which no point lies in the view (e.g. below a log axis)."""
    _, r = _render(fig)
    bad = []
    for ax in _data_axes(fig):
        ab = ax.get_window_extent(r)
        for ln in _data_lines(ax):
            xy = _line_pixels(ln)
            if len(xy) and not _inside(xy, ab, -1.0).any():
                bad.append(f"the line {ln.get_label()!r} ({ln.get_color()}) lies wholly outside the view of the axes {ax.get_ylabel()!r}")
    return bad


def _handle_style(h):
    if isinstance(h, Line2D):
        return ("line", mcolors.to_hex(h.get_color(), keep_alpha=True), str(h.get_linestyle()), round(float(h.get_linewidth()), 2), str(h.get_marker()))
    if isinstance(h, Patch):
        return ("patch", mcolors.to_hex(h.get_facecolor(), keep_alpha=True), mcolors.to_hex(h.get_edgecolor(), keep_alpha=True), h.get_hatch())
    return None


def _legends(fig: Figure):
    return [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None] + list(fig.legends)


def legend_alike_problems(fig: Figure) -> list[str]:
    """Legends with two entries drawn alike (the reader cannot tell which is which)."""
    bad = []
    for lg in _legends(fig):
        styles: dict = {}
        for h, t in zip(lg.legend_handles, lg.get_texts()):
            key = _handle_style(h)
            if key is not None and key in styles:
                bad.append(f"legend entries {styles[key]!r} and {t.get_text()!r} are drawn alike")
            styles.setdefault(key, t.get_text())
    return bad


#: How far (in) a legend may lie from the nearest panel it stands beside, above or below.
NEAR = 0.9


def legend_far_problems(fig: Figure) -> list[str]:
    """Legends far from every panel: not beside one (sharing half its height) nor above or
    below one (sharing half its width) within ``NEAR`` inches."""
    _, r = _render(fig)
    near = NEAR * fig.dpi
    boxes = [ax.get_window_extent(r) for ax in _data_axes(fig)]
    bad = []
    for lg in _legends(fig):
        lb = lg.get_window_extent(r)

        def close(b):
            over_y, over_x = min(lb.y1, b.y1) - max(lb.y0, b.y0), min(lb.x1, b.x1) - max(lb.x0, b.x0)
            gap_x, gap_y = max(b.x0 - lb.x1, lb.x0 - b.x1, 0.0), max(b.y0 - lb.y1, lb.y0 - b.y1, 0.0)
            return (over_y >= 0.5 * min(lb.height, b.height) and gap_x <= near) or (over_x >= 0.5 * min(lb.width, b.width) and gap_y <= near)

        if boxes and not any(close(b) for b in boxes):
            bad.append(f"legend {[t.get_text() for t in lg.get_texts()][:2]} lies far from every panel")
    return bad


def _own_texts(fig: Figure) -> set[int]:
    """The texts of the axes' frames (titles, axis labels, tick labels, offsets) and the
    legends' texts: they sit outside the data by construction (or are checked as legends)."""
    own = {id(fig._suptitle)} if fig._suptitle is not None else set()
    for ax in fig.axes:
        own |= {id(ax.title), id(ax._left_title), id(ax._right_title), id(ax.xaxis.label), id(ax.yaxis.label),
                id(ax.xaxis.offsetText), id(ax.yaxis.offsetText)}
        for axis in (ax.xaxis, ax.yaxis):
            for tk in axis.get_major_ticks() + axis.get_minor_ticks():
                own |= {id(tk.label1), id(tk.label2)}
    for lg in _legends(fig):
        own |= {id(t) for t in lg.get_texts()} | {id(lg.get_title())}
    return own


def cover_problems(fig: Figure) -> list[str]:
    """Legends and texts (annotations, notes) drawn over the data of an axes: a part of a
    data line, a point or a coloured segment inside their box."""
    texts, r = _render(fig)
    own = _own_texts(fig)
    boxes = [(f"legend {[t.get_text() for t in lg.get_texts()][:2]}", lg.get_window_extent(r)) for lg in _legends(fig)]
    boxes += [(_name(t), b) for t, b in texts if id(t) not in own]
    bad = []
    for ax in _data_axes(fig):
        ab = ax.get_window_extent(r)
        for name, b in boxes:
            inner = mtransforms.Bbox.intersection(b, ab)
            if inner is None or inner.width <= 2 * TOL or inner.height <= 2 * TOL:
                continue
            inner = mtransforms.Bbox.from_extents(inner.x0 + TOL, inner.y0 + TOL, inner.x1 - TOL, inner.y1 - TOL)
            for ln in _data_lines(ax):
                xy = _line_pixels(ln)
                if ln.get_linestyle() in ("None", "none", ""):
                    hit = int(_inside(xy, inner).sum())
                else:
                    hit = len(_clipped(xy, mtransforms.Bbox.from_extents(inner.x0 + 1, inner.y0 + 1, inner.x1 - 1, inner.y1 - 1))) // 2
                if hit:
                    bad.append(f"{name} covers the line {ln.get_label()!r} ({hit} segments or points) in the axes {ax.get_ylabel()!r}")
            pts = _data_points(ax)
            other = pts[_inside(pts, inner)] if not _data_lines(ax) else np.zeros((0, 2))
            if len(other):
                bad.append(f"{name} covers {len(other)} data points in the axes {ax.get_ylabel()!r}")
    return bad


#: Smallest share of its panel's height (of its larger side, for an equal-aspect panel: half
#: of it) that the data drawn in it spans, when no labelled limit needs the room.
FILL = 0.25
#: Samples that may lie apart from the others without setting the scale alone.
FEW = 3


def _trimmed_span(v: np.ndarray, few: int = FEW) -> float:
    """The span of ``v`` without its ``few`` most extreme values (split any way between the
    two ends)."""
    v = np.sort(np.asarray(v, dtype=float))
    n = len(v)
    if n <= 2 * few + 2:
        return float(v[-1] - v[0]) if n else 0.0
    return min(float(v[n - 1 - i] - v[j]) for i in range(few + 1) for j in range(few + 1 - i))


def _clipped(xy: np.ndarray, b) -> np.ndarray:
    """The ends of the parts of a polyline's segments (pixels) that lie in the box ``b``
    (Liang-Barsky), so that a segment which crosses a view counts with its visible part."""
    if len(xy) < 2:
        return xy[_inside(xy, b, -1.0)] if len(xy) else xy
    p0, d = xy[:-1], np.diff(xy, axis=0)
    t0, t1 = np.zeros(len(d)), np.ones(len(d))
    ok = np.ones(len(d), dtype=bool)
    for q, lo, hi in ((0, b.x0 - 1.0, b.x1 + 1.0), (1, b.y0 - 1.0, b.y1 + 1.0)):
        dq = d[:, q]
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = (lo - p0[:, q]) / dq, (hi - p0[:, q]) / dq
        flat = dq == 0
        ok &= ~flat | ((p0[:, q] >= lo) & (p0[:, q] <= hi))
        t0 = np.where(flat, t0, np.maximum(t0, np.minimum(ta, tb)))
        t1 = np.where(flat, t1, np.minimum(t1, np.maximum(ta, tb)))
    ok &= t0 <= t1
    return np.concatenate([p0[ok] + t0[ok, None] * d[ok], p0[ok] + t1[ok, None] * d[ok]])


def _data_points(ax, clip=None) -> np.ndarray:
    """The vertices (pixels) of the data lines, scatter points and coloured segments of
    ``ax``; with ``clip`` (a box) the ends of the lines' parts inside it instead (a line
    drawn between far vertices still shows where it crosses the box)."""
    def line(ln):
        xy = _line_pixels(ln)
        return _clipped(xy, clip) if clip is not None and ln.get_linestyle() not in ("None", "none", "") else xy

    pts = [line(ln) for ln in _data_lines(ax)]
    for c in ax.collections:
        if not c.get_visible():
            continue
        if isinstance(c, PathCollection) and len(c.get_offsets()) and _is_offset_data(c, ax):
            pts.append(c.get_offset_transform().transform(np.asarray(c.get_offsets(), dtype=float)))
        elif isinstance(c, LineCollection) and _is_data(c, ax):
            pts += [c.get_transform().transform(np.asarray(sg, dtype=float)) for sg in c.get_segments() if len(sg)]
    pts = [p[np.all(np.isfinite(p), axis=1)] for p in pts if len(p)]
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def _is_offset_data(c, ax) -> bool:
    try:
        return c.get_offset_transform().contains_branch(ax.transData)
    except ValueError:
        return False


def _limit_levels(ax) -> list[float]:
    """Pixel heights of the labelled limits drawn across ``ax`` ("limit ..." in the legend, and
    the unlabelled lines drawn like them: the other side of a symmetric limit), and of a zero
    baseline the axis was set to start at."""
    flat = [ln for ln in ax.get_lines() if ln.get_visible() and not _is_data(ln, ax) and np.ptp(np.asarray(ln.get_ydata(), dtype=float)) == 0]
    styles = {(mcolors.to_hex(ln.get_color()), str(ln.get_linestyle())) for ln in flat if ln.get_label().startswith("limit")}
    ys = [float(ln.get_ydata()[0]) for ln in flat if (mcolors.to_hex(ln.get_color()), str(ln.get_linestyle())) in styles]
    if ax.get_ylim()[0] == 0.0 and not ax.get_autoscaley_on():
        ys.append(0.0)
    return [float(ax.transData.transform((0.0, y))[1]) for y in ys]


def scale_problems(fig: Figure) -> list[str]:
    """Scales that the data the user came to see does not set: data spanning less than
    ``FILL`` of its panel's height when no labelled limit needs the room (squashed by a
    reference line or a band), a path filling less than half its equal-aspect panel, a scale
    or a colour scale that ``FEW`` samples or fewer set (a stale or held sample)."""
    _, r = _render(fig)
    bad = []
    for ax in _data_axes(fig):
        ab = ax.get_window_extent(r)
        name = ax.get_ylabel() or ax.get_title()[:40]
        pts = _data_points(ax)
        pts = pts[_inside(pts, ab, -1.0)]
        dense = _data_points(ax, clip=ab)
        dense = dense[_inside(dense, ab, -2.0)]
        if len(dense) < 2:
            continue
        if ax.get_aspect() == 1.0:
            frac = max(float(np.ptp(dense[:, 0])) / ab.width, float(np.ptp(dense[:, 1])) / ab.height)
            if frac < 2 * FILL:
                bad.append(f"the data fills {100 * frac:.0f} % of the equal-aspect panel {name!r}")
            continue
        if len(pts) < 2:
            continue
        lo, hi = float(pts[:, 1].min()), float(pts[:, 1].max())
        if hi - lo < 2.0:  # flat: a quantity that stays constant, drawn so
            continue
        need = [y for y in _limit_levels(ax) if ab.y0 - 1.0 <= y <= ab.y1 + 1.0] + [lo, hi]
        if (hi - lo) / ab.height < FILL and (max(need) - min(need)) / ab.height < 0.75:
            bad.append(f"the data spans {100 * (hi - lo) / ab.height:.0f} % of the height of the axes {name!r}")
        rest = _trimmed_span(pts[:, 1])
        if rest < FILL * (hi - lo):
            bad.append(f"{FEW} or fewer samples set the scale of the axes {name!r}: the others span {100 * rest / (hi - lo):.0f} % of it")
    for ax in fig.axes:
        for c in ax.collections:
            cb, a = getattr(c, "colorbar", None), c.get_array()
            if cb is None or a is None or not np.size(a):
                continue
            a = np.asarray(a, dtype=float).ravel()
            full, rest = float(c.norm.vmax - c.norm.vmin), _trimmed_span(a[np.isfinite(a)])
            if full > 0 and rest < FILL * full:
                bad.append(f"{FEW} or fewer samples set the colour scale {cb.ax.get_ylabel()!r}: the others span {100 * rest / full:.0f} % of it")
    return bad


def fill_problems(fig: Figure) -> list[str]:
    """Translucent fills of different colours that mostly cover one another (the eye sees
    their mix, neither colour)."""
    _, r = _render(fig)
    bad = []
    for ax in _data_axes(fig):
        ab = ax.get_window_extent(r)
        gx, gy = np.meshgrid(np.linspace(ab.x0, ab.x1, 120), np.linspace(ab.y0, ab.y1, 80))
        grid = np.column_stack([gx.ravel(), gy.ravel()])
        fills = []
        for c in ax.collections:
            fc = c.get_facecolor() if isinstance(c, PolyCollection) and c.get_visible() else []
            if len(fc) and fc[0][3] < 1.0:
                inside = np.zeros(len(grid), dtype=bool)
                for path in c.get_paths():
                    inside |= path.transformed(c.get_transform()).contains_points(grid)
                fills.append((c.get_label(), tuple(np.round(fc[0][:3], 3)), inside))
        for i, (la, ca, ma) in enumerate(fills):
            for lb_, cb, mb in fills[i + 1:]:
                small = min(int(ma.sum()), int(mb.sum()))
                if ca != cb and small and (ma & mb).sum() > 0.5 * small:
                    bad.append(f"the fills {la!r} and {lb_!r} of the axes {ax.get_ylabel()!r} overlap over {100 * (ma & mb).sum() / small:.0f} % of the smaller")
    return bad


#: Units that a line break must not separate from their number.
_UNIT_START = re.compile(r"^(N m|N|m|mm|cm|s|ms|rad|mrad|deg|Hz|kg|%|rad/s|m/s|mm/s|1/s|dB)(\b|$|[ ,;:)/])")


def break_problems(fig: Figure) -> list[str]:
    """Drawn texts broken between a number and its unit, or inside a unit ("N" / "m s/rad")."""
    texts, _ = _render(fig)
    bad = []
    for t, _ in texts:
        lines = t.get_text().split("\n")
        for a, b in zip(lines, lines[1:]):
            a, b = a.rstrip(), b.lstrip()
            if (re.search(r"\d$", a) and _UNIT_START.match(b)) or (re.search(r"\bN( m)?( s)?$", a) and re.match(r"^(m|s)\b", b)):
                bad.append(f"{_name(t)} breaks {a[-12:]!r} | {b[:12]!r}")
    return bad


# -------------------------------------------------------------------------- small runs


@pytest.fixture(scope="module")
def data(robot3):
    """Results of small runs, built once for all figures (about 10 s)."""
    return build_data(robot3)


class DyingPlant(LocalIO):
    """A :class:`~omnictrl.realtime.LocalIO` plant measured at the loop's sample times (its
    state at the last whole ``period``: the figure does not depend on the machine's wake-up
    jitter), killed at ``die`` s: its last datagram, made ``lag`` s before, arrives late (a
    new measurement, but stale, as a killed ``serve-plant``'s last one), then nothing: the
    watchdog stops the run."""

    def __init__(self, *args, period: float, die: float, lag: float, **kw):
        super().__init__(*args, **kw)
        self.period, self.die, self.lag, self.dead = period, die, lag, False

    def read(self):
        now = time.monotonic()
        if self._start is None:
            self._start = now
        if self.dead:
            return None
        at = now - self._start
        if at > self.die:
            self.dead, at = True, self.die - self.lag
        else:
            at = math.floor(at / self.period + 1e-6) * self.period
        while self._steps < round(at / self.h):
            self.plant.step(self._u.copy(), self.h)
            self._steps += 1
        self._seq += 1
        m = PlantMeasurement(self._seq, self._start + self._steps * self.h, now, float(self.plant.t), self.plant.state,
                             self.plant.wheel_speeds, self._u.copy(), ())
        self.log.append(m)
        return m


def _timed(res, lo: float, hi: float):
    """``res`` with seeded timing in place of the measured one (that varies with the
    machine's load): cycle times from ``lo`` to ``hi`` (s), jitter and compute below them."""
    import dataclasses

    rt = res.realtime
    rng = np.random.default_rng(1)
    n = rt.cycle.size
    compute = lo * rng.uniform(0.1, 0.5, n)
    cycle = np.sort(rng.uniform(lo, hi, n))[rng.permutation(n)]
    return dataclasses.replace(res, realtime=dataclasses.replace(rt, jitter=lo * rng.uniform(0.0, 0.3, n), compute=compute, cycle=cycle))


def build_data(robot3: oc.OmniRobot) -> dict:
    """The small runs behind the figures (also for rendering them by hand)."""
    from omnictrl.inverse import replay_feedforward
    from omnictrl.sweep import SweepTask
    from omnictrl.tuning import analyse_loop, body_step_response, design_pi, nonlinear_step_response

    d: dict = {"robot": robot3}
    for k in (1, 2, 3):
        case = oc.paper_case(k, robot3)
        d[f"case{k}"] = (case, case.simulate(robot3, dt=0.01))
    lem = oc.Lemniscate(amplitude=1.0, period=20.0)
    d["feasible"] = oc.check_feasibility(robot3, lem, lem.grid(0.05, 20.0))
    fast = oc.Lemniscate(amplitude=1.0, period=4.0)
    d["infeasible"] = oc.check_feasibility(robot3, fast, fast.grid(0.02, 4.0))
    d["replay_sat"] = replay_feedforward(robot3, fast, 4.0, 1e-3)
    d["replay_ok"] = replay_feedforward(robot3, oc.Lemniscate(amplitude=1.0, period=8.0), 8.0, 1e-3)
    problem = oc.PlanProblem(start=[0, 0, 0], goal=[2, 1, 1.57], objective="time", N=24, obstacles=(oc.Obstacle(1.0, 0.5, 0.2),), margin=0.05)
    d["plan"] = oc.plan(robot3, problem, method="multiple-shooting", solver="ipopt")
    rob = oc.RobotParams.robotino()
    d["robotino"] = rob
    d["plan_envelope"] = oc.plan(oc.OmniRobot(rob), oc.PlanProblem(start=[0, 0, 0], goal=[2.0, 1.0, 0.5], objective="time", N=30))
    d["plan_box"] = oc.plan(oc.OmniRobot(rob.replace(limits=oc.Limits(tau_max=0.6, omega_max=25.0))),
                            oc.PlanProblem(start=[0, 0, 0], goal=[2.0, 1.0, 0.5], objective="time", N=30))
    gains = design_pi(robot3, 20.0, 60.0)
    d["gains"] = gains
    plant = oc.OmniRobot(robot3.params.scaled(mass=1.2, Iz=1.2, friction=2e-3))
    dist = oc.Disturbances(noise_std=(5e-4, 5e-4, 1e-3, 2.5e-3, 2.5e-3, 5e-3), seed=0)
    ref8 = oc.Lemniscate(amplitude=1.0, period=8.0)
    d["dist"], d["plant"] = dist, plant
    d["loops"] = {
        "velocity loop": oc.closed_loop(plant, oc.VelocityLoop(robot3, gains, dt=0.005), ref8, 8.0, disturbances=dist, name="velocity loop"),
        "NMPC (RTI)": oc.closed_loop(plant, oc.NMPC(robot3, horizon=10, dt=0.05, backend="rti"), ref8, 8.0, disturbances=dist, name="NMPC (RTI)"),
        "feed-forward only": oc.closed_loop(plant, oc.FeedForward(robot3, dt=0.005), ref8, 8.0, disturbances=dist, name="feed-forward only"),
    }
    suite = oc.SensorSuite([oc.Encoders(2048), oc.Gyro(), oc.PoseFix(rate=10.0, latency=0.05)], dt=0.05, seed=0)
    mpc_of = oc.NMPC(robot3, horizon=10, dt=0.05, backend="rti", options=oc.MPCOptions(offset_free=0.2))
    d["ekf_loop"] = oc.closed_loop(plant, mpc_of, ref8, 8.0, estimator=oc.EKF(robot3, suite, 0.05), name="NMPC (RTI) on the EKF")
    odo = oc.Odometry(robot3, oc.SensorSuite([oc.Encoders(2048), oc.Gyro()], dt=0.05, seed=0), 0.05)
    d["odometry_loop"] = oc.closed_loop(plant, oc.NMPC(robot3, horizon=10, dt=0.05, backend="rti"), ref8, 8.0, estimator=odo, name="NMPC (RTI) on odometry")
    r4 = oc.OmniRobot(oc.RobotParams.four_wheel())
    d["robot4"] = r4
    d["violating"] = oc.closed_loop(r4, oc.FeedForward(r4, dt=0.05), oc.Line([0, 0, 0], [2, 1, 1.57], 2.0), 2.0)
    d["loop_report"] = analyse_loop(robot3, gains)
    d["loop_report4"] = analyse_loop(r4, design_pi(r4, 20.0, 60.0))
    d["step"] = (body_step_response(robot3, gains), nonlinear_step_response(robot3, gains, v=0.05, dt=0.005))
    d["step_rot"] = (body_step_response(robot3, gains, direction=2), nonlinear_step_response(robot3, gains, v=0.05 / 0.13, dt=0.005, direction=2))
    # A real-time run at 20 Hz whose plant dies at 2 s (its last measurement 40 ms old): the
    # figure of `omnictrl run` when serve-plant is killed (about 2.3 s of wall time).
    lem20 = oc.Lemniscate()
    d["realtime"] = realtime_run(oc.VelocityLoop(robot3, oc.PIGains(0.2, 2.5), dt=0.05), DyingPlant(robot3, x0=lem20.state(0.0), dt_plant=5e-3, period=0.05, die=2.0, lag=0.04),
                                 20.0, 10.0, reference=lem20, name="velocity loop at 20 Hz, real time")
    # Identification: a 4 s multisine on the rigid plant, every channel logged (the pose too),
    # fitted by multiple shooting in 1 s segments; the excitation of `omnictrl excite`.
    from omnictrl.identification import excitation, identify, record
    from omnictrl.plants import RigidPlant

    truth = oc.RobotParams(friction=0.02)
    prior = truth.scaled(mass=1.2, Iz=0.8, J=1.3, friction=0.01)
    ms = excitation(prior, 4.0, "multisine", dt=0.01, seed=3)
    noise = {"wheel_angles": 1e-3, "wheel_speeds": 1e-2, "gyro": 1e-3, "pose": [1e-3, 1e-3, 1e-3]}
    d["identification"] = identify(prior, record(RigidPlant(truth), ms.tau, 0.01, noise=noise, seed=8, name="est"), segment=1.0)
    d["excitation"] = excitation(robot3, 20.0, "multisine", area=(2.0, 2.0), dt=0.01, seed=0)
    d["excitation_tight"] = excitation(robot3, 20.0, "multisine", area=(0.3, 0.3), dt=0.01, seed=0)
    d["task"] = SweepTask(params=robot3.params, T=10.0, dt=0.005, noise=5e-4)
    # Sweep and Monte Carlo rows are made up with the columns of a sweep table: the figures are
    # under test here (a real sweep of 12 closed loops takes a minute; tests/test_sweep.py runs them).
    rows, i = [], 0
    for bw in (5.0, 10.0, 20.0, 40.0):
        for pm in (45.0, 60.0, 75.0):
            rows.append(dict(id=i, bandwidth=bw, phase_margin=pm, mass=1.2, Iz=1.2, friction=2e-3, status="ok",
                             rmse_position_m=1e-3 * (1 + (75 - pm) / 60) * 5 / bw, peak_torque_Nm=0.1 + bw / 400, Ms=1.0 + 0.4 * (75 - pm) / 30))
            i += 1
    d["sweep_rows"] = rows
    from omnictrl.plants import PlantFamily
    from omnictrl.robustness import family_run

    fam = PlantFamily(seed=0)
    d["family_runs"] = [family_run(fam, m, p, "rti-of", "p2p", keep=True) for m in (0, 1) for p in ("truth", "ekf")]
    rng = np.random.default_rng(0)
    d["mc_rows"] = [
        dict(id=k, bandwidth=20.0, phase_margin=60.0, mass=float(np.exp(rng.normal(0, 0.1))), Iz=float(np.exp(rng.normal(0, 0.1))),
             friction=float(rng.uniform(0, 5e-3)), status="ok", rmse_position_m=float(rng.uniform(1.2e-4, 2.5e-4)), peak_torque_Nm=float(rng.uniform(0.1, 0.15)))
        for k in range(30)
    ]
    from omnictrl.mpc import MPCOptions
    from omnictrl.obstacles import MovingObstacle, Wall

    lem = oc.Lemniscate(period=20.0)
    c3 = lem.state(np.array([3.0]))[0][:2]
    d["obstacles"] = [MovingObstacle(c3[0], c3[1] - 1.5, 0.25, vy=0.5), Wall(0.0, 1.0, -0.6)]
    ctrl = oc.NMPC(d["robot"], horizon=20, dt=0.05, options=MPCOptions(obstacles=2))
    d["obstacle_run"] = oc.closed_loop(d["robot"], ctrl, lem, T=4.0, obstacles=d["obstacles"])
    return d


def _case_title(case, suffix=""):
    return f"{case.title}: {case.expected}{suffix}"


FIGURES = {
    "case1": lambda d: P.plot_case(d["case1"][1], d["robot"].params, title=_case_title(d["case1"][0])),
    "case3": lambda d: P.plot_case(d["case3"][1], d["robot"].params, title=_case_title(d["case3"][0])),
    "case2_wheels": lambda d: P.plot_wheels(d["case2"][1], d["robot"].params.limits, title=f"{d['case2'][0].title}: wheels"),
    "case3_xy_time": lambda d: P.plot_xy_time(d["case3"][1], title="Case 3 (Fig. 10): X and Y grow together, phi stays phi0"),
    "path": lambda d: P.plot_path(d["case3"][1], d["robot"].params),
    "states": lambda d: P.plot_states(d["case2"][1]),
    "wheel_signals": lambda d: P.plot_wheel_signals(d["feasible"].t, d["feasible"].tau, d["feasible"].omega, d["feasible"].limits, title="lemniscate"),
    "inverse": lambda d: P.plot_feasibility(d["feasible"], d["robot"].params),
    "inverse_infeasible": lambda d: P.plot_feasibility(d["infeasible"], d["robot"].params),
    "replay": lambda d: P.plot_replay(d["replay_ok"], title="lemniscate"),
    "replay_saturated": lambda d: P.plot_replay(d["replay_sat"], title="lemniscate"),
    "plan": lambda d: P.plot_plan(d["plan"], d["robot"].params, limits=d["robot"].params.limits),
    "closed_loop": lambda d: P.plot_closed_loop(d["loops"]["NMPC (RTI)"], d["robot"].params,
                                                title="NMPC (rti) on the lemniscate; " + P.run_conditions(d["robot"].params, d["plant"].params, d["dist"])),
    "closed_loop_violating": lambda d: P.plot_closed_loop(d["violating"], d["robot4"].params, title="feed-forward, four wheels"),
    "bode": lambda d: P.plot_loop_bode(d["loop_report"], dt=0.005, bandwidth=20.0, phase_margin=60.0),
    "bode_default": lambda d: P.plot_loop_bode(d["loop_report"]),
    "bode_four_wheel": lambda d: P.plot_loop_bode(d["loop_report4"], bandwidth=20.0, phase_margin=60.0),
    "step": lambda d: P.plot_step_comparison(
        d["step"][0]["t"], d["step"][0]["y"], d["step"][1]["t"], d["step"][1]["y"], d["step"][0]["info"], d["step"][1]["info"],
        limits_report=d["step"][1]["result"].limits_report, rotation=d["step_rot"], title="steps of the PI loop at dt = 5 ms"),
    "step_vx_only": lambda d: P.plot_step_comparison(
        d["step"][0]["t"], d["step"][0]["y"], d["step"][1]["t"], d["step"][1]["y"], d["step"][0]["info"], d["step"][1]["info"]),
    "sweep": lambda d: P.plot_sweep(d["sweep_rows"], task=d["task"]),
    "sweep_no_task": lambda d: P.plot_sweep(d["sweep_rows"]),
    "montecarlo": lambda d: P.plot_monte_carlo(d["mc_rows"], task=d["task"]),
    "estimation": lambda d: P.plot_estimation(d["ekf_loop"]),
    "estimation_odometry": lambda d: P.plot_estimation(d["odometry_loop"]),
    "family": lambda d: P.plot_family_spread(d["family_runs"]),
    "realtime": lambda d: plot_run(d["realtime"], d["robot"].params, title="velocity loop at 20 Hz, real time on the lemniscate: watchdog"),
    "timing": lambda d: plot_timing(_timed(d["realtime"], 1e-3, 10e-3), title="velocity loop at 20 Hz, real time"),
    "timing_near_the_period": lambda d: plot_timing(_timed(d["realtime"], 20e-3, 45e-3), title="velocity loop at 20 Hz, real time"),
    "residuals": lambda d: (lambda f: (f, f.axes))(plot_residuals(d["identification"].predictions[0], title="estimation log 'est': measured vs predicted")),
    "excitation": lambda d: (lambda f: (f, f.axes))(plot_excitation(d["excitation"])),
    "excitation_tight": lambda d: (lambda f: (f, f.axes))(plot_excitation(d["excitation_tight"])),
    "torque_speed": lambda d: P.plot_torque_speed(d["robotino"], d["plan_envelope"].trajectory, title="minimum-time plan under the envelope"),
    "torque_speed_box_plan": lambda d: P.plot_torque_speed(d["robotino"], d["plan_box"].trajectory, title="the box-limited plan against the motor"),
    "obstacles": lambda d: P.plot_obstacle_run(d["obstacle_run"], d["obstacles"], d["robot"].params, margin=0.05, title="NMPC (rti) among obstacles"),
    "compare": lambda d: P.plot_comparison(d["loops"], title="lemniscate 1 m / 8 s; " + P.run_conditions(d["robot"].params, d["plant"].params, d["dist"])),
}
PATHS = ("case1", "case3", "path", "inverse", "inverse_infeasible", "plan", "closed_loop", "closed_loop_violating")


@pytest.fixture(scope="module")
def figs(data):
    cache: dict = {}

    def get(name):
        if name not in cache:
            cache[name] = FIGURES[name](data)
        return cache[name]

    return get


def test_every_figure_function_is_covered():
    """A new figure function in plotting.py needs its entry in FIGURES."""
    drawn = {"plot_case", "plot_wheels", "plot_xy_time", "plot_path", "plot_states", "plot_wheel_signals", "plot_feasibility", "plot_replay",
             "plot_plan", "plot_closed_loop", "plot_loop_bode", "plot_step_comparison", "plot_sweep", "plot_monte_carlo", "plot_comparison",
             "plot_estimation", "plot_family_spread", "plot_torque_speed", "plot_obstacle_run"}
    assert {n for n in P.__all__ if n.startswith("plot_")} <= drawn | {"plot_xy"}  # plot_xy draws every path


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_no_text_overlaps_another_or_leaves_the_figure(figs, name):
    fig, _ = figs(name)
    assert text_problems(fig) == []


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_legends_lie_outside_the_data(figs, name):
    fig, _ = figs(name)
    assert legend_problems(fig) == []


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_axes_are_labelled_with_one_unit(figs, name):
    fig, _ = figs(name)
    assert label_problems(fig) == []


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_figures_have_a_title(figs, name):
    fig, _ = figs(name)
    assert fig.get_suptitle().strip()


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_no_text_breaks_between_a_number_and_its_unit(figs, name):
    fig, _ = figs(name)
    assert break_problems(fig) == []


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_every_series_shows_in_its_view(figs, name):
    fig, _ = figs(name)
    assert hidden_problems(fig) == []


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_no_two_legend_entries_are_drawn_alike(figs, name):
    fig, _ = figs(name)
    assert legend_alike_problems(fig) == []


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_legends_lie_next_to_their_panels(figs, name):
    fig, _ = figs(name)
    assert legend_far_problems(fig) == []


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_no_legend_or_text_covers_the_data(figs, name):
    fig, _ = figs(name)
    assert cover_problems(fig) == []


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_the_data_sets_the_scales(figs, name):
    fig, _ = figs(name)
    assert scale_problems(fig) == []


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_no_two_translucent_fills_mix_their_colours(figs, name):
    fig, _ = figs(name)
    assert fill_problems(fig) == []


@pytest.mark.parametrize("name", PATHS)
def test_footprint_time_stamps_lie_outside_the_footprints(figs, data, name):
    fig, _ = figs(name)
    params = data["robot4"].params if name == "closed_loop_violating" else data["robot"].params
    stamps = [t for ax in fig.axes for t in ax.texts if t.get_text().endswith(" s")]
    assert stamps
    assert footprint_problems(fig, params) == []


# ------------------------------------------------------------- the listed defects, fixed


def _legend_texts(ax):
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_case2_wheels_one_curve_for_identical_wheels_and_the_excess_annotated(figs):
    fig, (ax_t, ax_w) = figs("case2_wheels")
    assert [t for t in _legend_texts(ax_w) if t.startswith(("all", "wheel"))] == ["all 3 wheels (identical)"]
    assert [t for t in _legend_texts(ax_t) if t.startswith(("all", "wheel"))] == ["all 3 wheels (identical)"]
    assert any("limit ±25 rad/s" == t for t in _legend_texts(ax_w))
    # The worst sample is marked, its value in the mark's legend entry (a note in the axes hid the curve).
    assert "worst 107.8 rad/s = 4.31x the limit\n(wheel 1, t = 10 s)" in _legend_texts(ax_w) and not ax_w.texts
    assert "OVER THE LIMIT" in ax_w.get_title()
    # The torque is held up to the last sample: the stairs reach T.
    assert max(np.max(ln.get_xdata()) for ln in ax_t.get_lines() if len(ln.get_xdata()) > 2) == pytest.approx(10.0)


def test_plan_figure_heading_panel_keep_out_label_and_stairs_to_T(figs, data):
    fig, axes = figs("plan")
    ax_p, ax_t, ax_w, ax_phi = axes
    T = data["plan"].T
    assert ax_phi.get_ylabel() == "phi [rad]"
    assert any("keep-out" in t for t in _legend_texts(ax_p))
    assert max(np.max(ln.get_xdata()) for ln in ax_t.get_lines() if len(ln.get_xdata()) > 2) == pytest.approx(T)
    assert any(t.startswith("limit ±0.6 N m") for t in _legend_texts(ax_t))


def test_closed_loop_figure_one_unit_per_error_axis_and_conditions(figs):
    fig, axes = figs("closed_loop")
    labels = {ax.get_ylabel() for ax in axes}
    assert {"position error [mm]", "heading error [deg]", "wheel speed [rad/s]", "applied torque [N m]"} <= labels
    title = fig.get_suptitle()
    for word in ("friction", "noise", "delay", "clipped"):
        assert word in title
    assert any(hasattr(ax, "_colorbar") and "position error [mm]" in ax.get_ylabel() for ax in fig.axes)  # error-coloured path
    assert any(ax.get_title().startswith("zoom") for ax in axes)


def test_bode_in_dB_to_the_nyquist_frequency_with_targets_and_sensitivity(figs):
    fig, (ax_m, ax_p) = figs("bode")
    assert ax_m.get_ylabel() == "magnitude [dB]"
    assert ax_m.get_xlim()[1] == pytest.approx(math.pi / 0.005)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert sum("translation" in s and "continuous" in s for s in labels) == 1  # the two identical modes: one entry
    assert sum("rotation" in s and "continuous" in s for s in labels) == 1
    assert any("|S|" in s for s in labels)
    assert any("design target: crossover 20 rad/s" in s for s in labels)
    assert any("design target: phase margin 60 deg" in s for s in labels)
    assert any("Nyquist" in s for s in labels)


def test_step_figure_has_the_rotation_mode(figs):
    fig, axes = figs("step")
    assert [ax.get_ylabel() for ax in axes] == ["vx / vx* [-]", "omega / omega* [-]"]
    assert all(len(ax.get_lines()) >= 2 for ax in axes)


def test_sweep_ticks_at_the_swept_values(figs, data):
    fig, axes = figs("sweep")
    fig.canvas.draw()
    for ax in axes:
        assert [t.get_text() for t in ax.get_xticklabels()] == ["5", "10", "20", "40"]


@pytest.mark.parametrize("name", ["estimation", "estimation_odometry"])
def test_estimation_heading_in_mrad_as_the_console_and_the_errors_set_the_scales(figs, data, name):
    fig, (ax_p, ax_xy, ax_h, ax_v, ax_n, *_) = figs(name)
    es = data["ekf_loop" if name == "estimation" else "odometry_loop"].estimation
    assert ax_h.get_ylabel() == "heading estimation error [mrad]"
    assert f"heading RMSE {es.heading_rmse * 1e3:.3g} mrad" in " ".join(fig.get_suptitle().split())  # as _estimation_line prints it
    for ax, cols, scale in ((ax_xy, (0, 1), 1e3), (ax_h, (2,), 1e3), (ax_v, (3, 4), 1e3)):
        assert not ax.collections  # the bounds are lines: X's and Y's cannot mix into one colour
        top = max(np.abs(es.error[:, c]).max() * scale for c in cols)
        lo, hi = ax.get_ylim()
        assert hi >= top and hi < 4 * top  # the error fills its panel; a wide start-up bound is clipped
        for ln in ax.get_lines():  # a bound cut by the view says so, with its width
            if "±3σ" in ln.get_label() and ln.get_transform() == ax.transData:
                assert (np.max(ln.get_ydata()) > hi) == ("(clipped:" in ln.get_label())
            elif "±3σ" in ln.get_label():
                assert "beyond the view (on its edges)" in ln.get_label()


def test_comparison_has_torque_and_heading_panels_and_one_outside_legend(figs):
    fig, axes = figs("compare")
    labels = [ax.get_ylabel() for ax in axes]
    assert "|heading error| [deg]" in labels and "peak |torque| over the wheels [N m]" in labels
    assert all(ax.get_legend() is None for ax in axes) and len(fig.legends) == 1


def test_comparison_says_what_is_shaded_hides_no_line_and_names_a_series_below_its_log_axis(figs, data):
    fig, (ax_p, ax_e, ax_t, ax_h, ax_w) = figs("compare")
    # A title promises shading exactly when something is shaded.
    for ax, check in ((ax_t, "torque"), (ax_w, "speed")):
        over = any(getattr(r.limits_report, check).intervals for r in data["loops"].values())
        assert bool(ax.patches) == over and ("shaded: over the limit" in ax.get_title()) == over
        assert ("no sample over the limit" in ax.get_title()) == (not over)
    # No line is wide enough to hide the others.
    widths = [ln.get_linewidth() for ax in (ax_p, ax_e, ax_t, ax_h, ax_w) for ln in _data_lines(ax) if ln.get_label() != "reference"]
    assert max(widths) <= 1.8 and max(widths) <= 2.0 * min(widths)
    # Feed-forward never reads the state: its heading stays at round-off, below the log axis,
    # where it is drawn along the edge and named.
    texts = [t.get_text() for t in fig.legends[0].get_texts()]
    ff = next(t for t in texts if t.startswith("feed-forward only"))
    assert "heading error below the log axis throughout: at most" in ff
    assert sum(t.startswith("limit") for t in texts) == 1 and "±0.6 N m on the torque, ±25 rad/s on the wheel speed" in texts[-1]


def test_comparison_shades_nothing_and_says_so_when_no_limit_is_exceeded(robot3, data):
    slow, plant = oc.Lemniscate(amplitude=1.0, period=20.0), data["plant"]
    ok = {"velocity loop": oc.closed_loop(plant, oc.VelocityLoop(robot3, oc.PIGains(0.2, 2.5), dt=0.01), slow, 2.0, disturbances=data["dist"]),
          "feed-forward only": oc.closed_loop(plant, oc.FeedForward(robot3, dt=0.05), slow, 2.0)}
    assert not any(r.limits_report.violations for r in ok.values())
    fig, (_, _, ax_t, _, ax_w) = P.plot_comparison(ok, title="within the limits")
    assert all("no sample over the limit" in ax.get_title() and not ax.patches for ax in (ax_t, ax_w))
    # Feed-forward on the exact model: no heading error at all; drawn along the edge, and said.
    ff = [t.get_text() for t in fig.legends[0].get_texts()][2]
    assert "heading error below the log axis throughout: zero" in ff, ff


# ------------------------------------------------------------------ the checks have teeth


def test_the_checks_catch_the_old_figures(data):
    """Defects of the earlier figures, rebuilt as they were drawn, are reported."""
    # sweep.png: default log ticks over 5..40 rad/s print "3x10^1" into "4x10^1".
    fig = Figure(figsize=(13, 4.2), layout="constrained")
    for ax in fig.subplots(1, 3):
        ax.semilogx([5, 10, 20, 40], [1, 2, 3, 4], "o-")
        ax.set_xlabel("designed bandwidth [rad/s]")
    assert any(p.startswith("overlap") and "10^{1}" in p for p in text_problems(fig))
    # case2_wheels.png: the legend inside the axes, over the curve and the worst-sample note.
    tr = data["case2"][1]
    fig = Figure(figsize=(8, 5.5), layout="constrained")
    ax_t, ax_w = fig.subplots(2, 1, sharex=True)
    for i in range(3):
        ax_t.step(tr.t[:-1], tr.u[:, i], where="post", label=f"tau{i + 1}")
        ax_w.plot(tr.t, tr.omega[:, i], label=f"omega{i + 1}")
    for ax, lim in ((ax_t, 0.6), (ax_w, 25.0)):
        ax.axhline(lim, color="r", ls="--", label="limit")
        ax.axhline(-lim, color="r", ls="--")
    ax_w.annotate("worst 4.31x", (10.0, tr.omega[-1, 0]), textcoords="offset points", xytext=(-6, -12), ha="right", fontsize=8)
    ax_w.set_title("wheel speed OVER THE LIMIT: 769 of 1001 samples, worst 4.31x (wheel 1) at t = 10 s, first at 2.32 s", fontsize=8)
    for ax in (ax_t, ax_w):
        ax.legend(loc="upper right", fontsize=8, ncols=4)
    ax_t.set_ylabel("torque [N m]")
    ax_w.set_ylabel("wheel speed [rad/s]")
    ax_w.set_xlabel("t [s]")
    fig.suptitle("Case 2: 1 N m about Z: wheels")
    assert len(legend_problems(fig)) == 2 and any("worst 4.31x" in p for p in text_problems(fig))
    # mpc/closed_loop.png: one axis for two units, and no time label under its ticks.
    fig = Figure(figsize=(6, 3), layout="constrained")
    ax = fig.add_subplot()
    ax.plot([0, 1], [0, 1])
    ax.set_ylabel("deviation [m, rad]")
    assert len(label_problems(fig)) == 2
    fig.axes[0].set_ylabel("error")
    assert len(label_problems(fig)) == 2


def test_the_new_checks_catch_the_old_figures():
    """Defects of issue 21 (finding 13), rebuilt as the figures drew them, are reported."""
    # compare.png: the title wrapped between "0.002" and "N m s/rad".
    fig = Figure(figsize=(14, 3), layout="constrained")
    fig.suptitle("controller comparison: lemniscate 1 m / 20 s; plant mass and Iz x1.2, wheel friction 0.002\n"
                 "N m s/rad, noise std 1 mm, 2 mrad (seed 0), no input delay, torques clipped at 0.6 N m")
    assert any("0.002' | 'N m s/rad" in p for p in break_problems(fig)), break_problems(fig)
    fig.suptitle("plant mass and Iz x1.2, wheel friction 0.002 N m\ns/rad, noise std 0.5 mm")
    assert len(break_problems(fig)) == 1
    # compare.png: a series below the log axis, and the two limits drawn alike in the legend.
    fig = Figure(figsize=(8, 4), layout="constrained")
    ax = fig.add_subplot()
    ax.plot([0, 1, 2], [1e-1, 1e-2, 3e-2], lw=3.2)
    ax.plot([0, 1, 2], [7e-14, 5e-14, 6e-14], ":")
    ax.set_yscale("log")
    ax.set_ylim(1e-7, 1.0)
    ax.axhline(0.6, color="r", ls="--", lw=1, label="limit ±0.6 N m (torque)")
    ax.axhline(0.5, color="r", ls="--", lw=1, label="limit ±25 rad/s (wheel speed)")
    ax.set_ylabel("|heading error| [deg]")
    fig.legend(loc="outside lower center")
    assert len(hidden_problems(fig)) == 1 and len(legend_alike_problems(fig)) == 1
    # sweep.png: the legend in the figure's upper right corner, beside the title.
    fig = Figure(figsize=(14, 4.8), layout="constrained")
    for ax in fig.subplots(1, 3):
        ax.plot([5, 10, 20, 40], [1, 2, 3, 4], "o-", label="PM 45 deg")
        ax.plot([5, 10, 20, 40], [2, 2, 3, 5], "s-", label="PM 60 deg")
    fig.legend(*fig.axes[0].get_legend_handles_labels(), loc="outside right upper", fontsize=8)
    fig.suptitle("velocity-loop tuning sweep: closed loop on the lemniscate\nlemniscate 1 m / 20 s, T = 10 s")
    assert len(legend_far_problems(fig)) == 1
    # estimation.png: the ±30 mm start-up band sets the scale of a 1-2 mm error, and the X
    # and Y bands, translucent and alike, mix into one colour.
    t = np.linspace(0.0, 20.0, 401)
    band = 3.0 * (1.5 + 20.0 * np.exp(-t / 1.5))
    fig = Figure(figsize=(5, 3.5), layout="constrained")
    ax = fig.add_subplot()
    ax.plot(t, 1.5 * np.sin(t), color="C0")
    ax.plot(t, 1.0 * np.cos(t), color="C3")
    ax.fill_between(t, -band, band, color="C0", alpha=0.18, lw=0, label="X error: ±3σ")
    ax.fill_between(t, -band * 1.02, band * 1.02, color="C3", alpha=0.18, lw=0, label="Y error: ±3σ")
    ax.set_ylabel("position estimation error [mm]")
    assert any("spans" in p for p in scale_problems(fig)) and len(fill_problems(fig)) == 1
    # timing.png: a 50 ms period line over cycle times of 1 to 10 ms.
    fig = Figure(figsize=(5, 3.5), layout="constrained")
    ax = fig.add_subplot()
    ax.plot(t, 1.0 + 9.0 * np.abs(np.sin(3 * t)), ".", ms=2)
    ax.axhline(50.0, color="r", lw=1.0, label="period 50 ms")
    ax.set_ylim(0.0, 55.0)
    assert any("spans" in p for p in scale_problems(fig))
    ax.lines[-1].set_label("limit 50 ms")  # a labelled limit may need the room
    fig.canvas.draw()
    _RENDERED.clear()
    assert scale_problems(fig) == []

    # Identification residuals: the legend inside, over the data at the end of the run, and
    # m and rad on one axis.
    fig = Figure(figsize=(6, 3), layout="constrained")
    ax = fig.add_subplot()
    for j in range(3):
        ax.plot(t, (j + 1) * 0.1 * np.sin(t + j), "-", lw=1, color=f"C{j}", label=("X [m]", "Y [m]", "phi [rad]")[j])
    ax.set_ylabel("pose X, Y, phi [m, rad]")
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=7, ncols=3, loc="upper right")
    assert len(legend_problems(fig)) == 1 and len(label_problems(fig)) == 1
    assert any("covers the line 'phi [rad]'" in p for p in cover_problems(fig)), cover_problems(fig)
    # excitation.png: a 2 x 2 m area sets the view of a path of 0.25 m.
    fig = Figure(figsize=(5, 5), layout="constrained")
    ax = fig.add_subplot()
    ax.add_patch(Rectangle((-1, -1), 2, 2, fill=False, ec="r"))
    ax.plot(0.12 * np.cos(t), 0.06 * np.sin(2 * t))
    ax.set_aspect("equal")
    ax.set_xlim(-1.1, 1.1)
    ax.set_ylim(-1.1, 1.1)
    assert any("equal-aspect panel" in p for p in scale_problems(fig)), scale_problems(fig)


def test_the_checks_catch_the_old_realtime_figure(data):
    """closed_loop.png of `omnictrl run` when the plant was killed, drawn as it was (the run
    up to its last new measurement, every state in the scales): the stale last measurement
    sets the error axis and the colour scale; and the controller-time histogram's log ticks
    as they were labelled run together."""
    import dataclasses

    res, params = data["realtime"], data["robot"].params
    tr, e = res.trajectory, int(np.flatnonzero(res.realtime.tracked)[-1])
    old = dataclasses.replace(res, trajectory=oc.Trajectory(t=tr.t[: e + 1], x=tr.x[: e + 1], u=tr.u[:e], omega=tr.omega[: e + 1], name=tr.name),
                              reference=res.reference[: e + 1], measured=res.measured[:e], commanded=res.commanded[:e], status=list(res.status[:e]),
                              solve_times=res.solve_times[:e], messages=list(res.messages[:e]), realtime=None)
    fig, _ = P.plot_closed_loop(old, params, title="the old figure")
    got = scale_problems(fig)
    assert any("samples set the scale of the axes 'position error [mm]'" in p for p in got), got
    assert any("samples set the colour scale" in p for p in got), got
    # Its stop written along the stop line, over the torques commanded after the plant died;
    # the worst wheel speed of a limit check in a boxed note over the curves.
    fig, axes = P.plot_closed_loop(old, params, title="the old figure")
    ax_t = axes[2]
    t_stop = float(tr.t[-1])
    ax_t.step(tr.t[e:], np.linspace(0.0, 0.5, len(tr.t) - e), where="post", ls="--")
    ax_t.set_xlim(right=t_stop + 0.1)
    ax_t.text(t_stop, 0.96, "watchdog: safe stop at 2.2 s ", transform=ax_t.get_xaxis_transform(), ha="right", va="top", fontsize=8, rotation=90)
    ax_w = axes[5]
    k = int(np.argmin(np.abs(res.fine.t - 1.0)))
    ax_w.annotate("worst 10.3 rad/s = 0.41x the limit\n(wheel 2, t = 1 s)", (1.0, res.fine.omega[k, 1]), textcoords="offset points",
                  xytext=(0, 0), ha="center", va="center", fontsize=8, bbox=dict(boxstyle="round,pad=0.25", fc="w", alpha=0.9))
    _RENDERED.clear()
    got = cover_problems(fig)
    assert any(p.startswith("Text 'watchdog") for p in got) and any(p.startswith("Annotation 'worst") for p in got), got
    fig = Figure(figsize=(4, 2.5), layout="constrained")
    ax = fig.add_subplot()
    st = np.geomspace(0.15, 5.0, 139)
    ax.hist(st, bins=np.geomspace(st.min(), st.max(), 40))
    ax.set_xscale("log")
    ax.set_xlabel("controller time per sample [ms]")
    ax.set_ylabel("number of samples [-]")
    assert any(p.startswith("overlap") for p in text_problems(fig)), text_problems(fig)


@pytest.mark.parametrize("lo, ratio", [(0.15, 25.0), (0.15, 33.0), (0.01, 60.0), (0.2, 100.0), (0.05, 300.0), (0.01, 1e4)])
def test_controller_time_log_ticks_stay_apart(data, lo, ratio):
    """A wide range of solve times (a real-time run: 0.15 to 5 ms) gets a log axis: its tick
    labels are plain numbers that do not run together (the minor ones did, '2x10^-1 3x10^-1 ...')."""
    import dataclasses

    res = data["violating"]
    st = np.geomspace(lo, lo * ratio, res.solve_times.size) * 1e-3
    fig, axes = P.plot_closed_loop(dataclasses.replace(res, solve_times=st), data["robot4"].params, title="feed-forward, four wheels")
    assert text_problems(fig) == []
    ax_h = axes[3]
    assert ax_h.get_xscale() == "log"
    shown = [t for t, _ in _render(fig)[0] if t in ax_h.get_xticklabels(minor=True) or t in ax_h.get_xticklabels()]
    assert len(shown) >= 2 and all(re.fullmatch(r"[\d.e+\-]+", t.get_text()) for t in shown), [t.get_text() for t in shown]


def test_realtime_figure_scaled_by_the_current_measurements_and_titled_with_both_errors(figs, data):
    res = data["realtime"]
    rt = res.realtime
    fig, (ax_p, ax_e, ax_t, ax_h, ax_z, ax_w, ax_he) = figs("realtime")
    assert rt.outcome == "watchdog"
    e = int(np.flatnonzero(rt.tracked)[-1])
    pe = res.position_error[: e + 1] * 1e3
    stale = np.asarray(rt.fresh[: e + 1]) & (rt.age[: e + 1] > np.median(rt.age[rt.fresh]) + 0.5 * rt.period)
    assert stale.sum() == 1 and stale[e]  # the killed plant's last datagram: new, but 40 ms old
    assert pe[e] > 10 * pe[:e].max()
    # The scales are the current measurements': the stale one is clipped and said.
    lo, hi = ax_e.get_ylim()
    assert hi < 2 * max(pe[:e].max(), np.nanmax(_plant_curve(ax_e))) and hi < pe[e]
    assert any(f"held or stale, clipped: {pe[e]:.3g} mm at {res.trajectory.t[e]:.4g} s" == t for t in ax_e.get_legend_handles_labels()[1])
    assert ax_z.get_title() == f"zoom at the largest error, t = {res.trajectory.t[int(np.argmax(pe[:e]))]:.4g} s"
    cb = next(c.colorbar for c in ax_p.collections if getattr(c, "colorbar", None) is not None)
    assert cb.extend == "max" and cb.mappable.norm.vmax == pytest.approx(pe[:e].max())
    # The title names which error is which, with the figures the console prints.
    title = " ".join(fig.get_suptitle().split())
    assert f"tracking error (the plant at the sample times, up to the last measurement at t = {rt.last_measurement_time:.3f} s) RMSE {rt.plant_rmse * 1e3:.3g} mm" in title
    assert f"as measured (the state each sample used, against the reference at the sample time, over the {rt.measured_states} states" in title
    assert f"RMSE {rt.measured_rmse * 1e3:.3g} mm, max {rt.measured_max_error * 1e3:.3g} mm" in title


@pytest.mark.parametrize("name", ["timing", "timing_near_the_period"])
def test_timing_cycle_times_set_their_scale_and_the_legend_names_the_axis_quantity(figs, data, name):
    fig, (_, _, ax_c) = figs(name)
    cycle = np.asarray(next(ln for ln in ax_c.get_lines() if ln.get_label().startswith("cycle time")).get_ydata())
    top, per = cycle.max(), data["realtime"].realtime.period * 1e3
    labels = ax_c.get_legend_handles_labels()[1]
    assert labels[0] == "cycle time (deadline to command written)" and ax_c.get_ylabel() == "cycle time [ms]"
    period = [ln for ln in ax_c.get_lines() if ln.get_label().startswith("period")]
    if name == "timing":  # 1 to 10 ms of a 50 ms period: the cycles set the scale, the period is marked above
        assert ax_c.get_ylim()[1] == pytest.approx(1.15 * top)
        assert labels[1] == f"period {per:g} ms, above the view (cycles up to {100 * top / per:.0f} % of it)"
        assert period[0].get_transform() == ax_c.transAxes
    else:  # near the period: drawn
        assert labels[1] == f"period {per:g} ms" and ax_c.get_ylim()[1] == pytest.approx(1.1 * per)


def test_residuals_one_unit_per_axis_and_each_row_says_which_colour_is_which(figs):
    fig, axes = figs("residuals")
    left, right = axes[0::2], axes[1::2]
    assert [ax.get_ylabel() for ax in left] == ["wheel angles [rad]", "wheel speeds [rad/s]", "yaw rate (gyro) [rad/s]", "pose X, Y [m]", "pose heading phi [rad]"]
    assert [ax.get_ylabel() for ax in right] == ["residual [rad]", "residual [rad/s]", "residual [rad/s]", "residual [m]", "residual [rad]"]
    legends = [[t.get_text() for t in ax.get_legend().get_texts()] if ax.get_legend() else None for ax in right]
    assert legends == [["wheel 1", "wheel 2", "wheel 3"]] * 2 + [None, ["X", "Y"], None]
    assert all(ax.get_legend() is None for ax in left)


@pytest.mark.parametrize("name, whole", [("excitation", False), ("excitation_tight", True)])
def test_excitation_path_sets_its_panel_and_the_area_is_said(figs, data, name, whole):
    fig, (ax_p, ax_t, ax_w) = figs(name)
    ex = data[name]
    w, d = ex.area
    x0, x1 = ax_p.get_xlim()
    assert (x1 - x0 >= w) == whole  # the area drawn whole only when the path reaches half of it
    area = next(t for t in ax_p.get_legend_handles_labels()[1] if t.startswith("area"))
    assert ("beyond the view" in area) == (not whole)
    assert [t.get_text() for t in ax_t.get_legend().get_texts()] == ["wheel 1", "wheel 2", "wheel 3", "limit ±0.6 N m"]


def _plant_curve(ax) -> np.ndarray:
    return next(np.asarray(ln.get_ydata(), dtype=float) for ln in ax.get_lines() if ln.get_label().startswith("plant at the sample times"))


@pytest.mark.parametrize("scale", [1e-2, 0.3, 1.0, 3.0, 100.0])
def test_controller_time_ticks_stay_apart_whatever_the_measured_times(data, scale):
    """Solve times are measured, so the histogram's range differs from run to run: its tick
    labels must not collide at any range (they did for some, e.g. 0.0100 ... 0.0250 ms)."""
    import dataclasses

    res = data["violating"]
    st = np.random.default_rng(0).uniform(0.01, 0.025, res.solve_times.size) * 1e-3 * scale
    fig, _ = P.plot_closed_loop(dataclasses.replace(res, solve_times=st), data["robot4"].params, title="feed-forward, four wheels")
    assert text_problems(fig) == []
