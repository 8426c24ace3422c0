"""The layout stored in a recording: one tab per run, a compare tab, and the colours they use.

:func:`build_blueprint` gives the Rerun blueprint that ``rerun file.rrd`` (or the web
viewer) opens with.  The recording (:mod:`atls.outputs.recording`) draws every signal in the
colours named here, and the views' titles say what those colours are: a run tab's
plots have no legend, because a legend drawn over a plot covered much of it (the
joint plots have four to six entries per joint).  Hovering a line still names it.

The compare tab shows the runs' own entities (only r is stored once more, see below),
restyled per run by visualizer overrides: one colour and one legend entry (the run's name) per
run; r once in black (again, in the run's colour, only for a run whose r differs).

The viewer draws a plot's entities in the order of their paths, the last on top, and
has no draw order of its own for lines: so r, which the no_filter runs follow exactly,
is the top-level :data:`NOMINAL_R` (drawn after every ``/runs/...`` entity, thin, on
top), and the runs' lines get thinner in path order, so that a run that coincides
with one drawn later still shows around it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import rerun as rr
import rerun.blueprint as rrb
from rerun.blueprint.visualizers import Visualizer

from atls.experiment.units import Units

__all__ = ["build_blueprint", "TIMELINE", "COLORS", "JOINT_COLORS", "RUN_COLORS", "rgb", "joint_color_key",
           "ERROR_LOG10", "NOMINAL_R"]

TIMELINE = "time"
"""Name of the (duration) timeline every series is logged on."""

ERROR_LOG10 = "error_log10"
"""Entity (under a run) holding log10 of the tracking error: Rerun 0.41's plots have no
log scale, and on a linear one no_filter's 0.16 m flattens every filtered run's 1e-4 m."""

NOMINAL_R = "/timelaw/r"
"""Entity of the nominal time law r(t) the compare tab draws (the first run's r): at the top
level, so that it sorts after ``/runs`` and is drawn above the runs."""

RGB = tuple[int, int, int]

COLORS: dict[str, RGB] = {
    "blue": (31, 119, 180), "orange": (255, 127, 14), "green": (44, 160, 44), "red": (214, 39, 40),
    "purple": (148, 103, 189), "brown": (140, 86, 75), "pink": (227, 119, 194), "olive": (188, 189, 34),
    "cyan": (23, 190, 207), "grey": (127, 127, 127), "black": (0, 0, 0),
}
"""Every colour the recording draws with, by the name the view titles use."""

JOINT_COLORS = ("blue", "orange", "green", "purple", "brown", "pink", "olive")
"""Joint i's colour in the torque and velocity plots: ``JOINT_COLORS[i % 7]``."""

RUN_COLORS = ("blue", "orange", "green", "purple", "brown", "pink", "cyan", "olive", "grey")
"""Run k's colour in the compare tab.  No red and no black: r is red in the run tabs and
black in the compare tab."""

_NO_LEGEND = rrb.PlotLegend(visible=False)


def rgb(name: str) -> RGB:
    """The RGB triple of a colour of :data:`COLORS`."""
    return COLORS[name]


def joint_color_key(joint_names: Sequence[str]) -> str:
    """``q1 blue, q2 orange, ...``: the joint colours of the torque and velocity plots."""
    return ", ".join(f"{j} {JOINT_COLORS[i % len(JOINT_COLORS)]}" for i, j in enumerate(joint_names))


@dataclass(frozen=True)
class _Frame:
    """What every view of the blueprint shares: the time shown and the units in the titles."""

    t_show: float | None
    units: Units | None

    def unit(self, field: str) -> str:
        """`` [m]`` for a title, or nothing when the units are unknown."""
        return f" [{getattr(self.units, field)}]" if self.units is not None else ""

    def plot(self, origin: str, title: str, *, contents: Sequence[str] | None = None, legend=_NO_LEGEND,
             overrides=None, axis_y: rrb.ScalarAxis | None = None) -> rrb.TimeSeriesView:
        """A time-series view; its time axis opens on ``[0, t_show]`` (the motion, not the
        whole duration: the paper's runs end at 8 s of 14).  Zooming out still shows all."""
        axis_x = None
        if self.t_show is not None:
            axis_x = rrb.TimeAxis(view_range=rr.TimeRange(start=rr.TimeRangeBoundary.absolute(seconds=0.0),
                                                          end=rr.TimeRangeBoundary.absolute(seconds=self.t_show)))
        kw = {} if contents is None else {"contents": list(contents)}
        return rrb.TimeSeriesView(origin=origin, name=title, plot_legend=legend, overrides=overrides,
                                  axis_x=axis_x, axis_y=axis_y, **kw)


def _run_tab(name: str, with_plane: bool, bounded: bool, f: _Frame) -> rrb.Container:
    """One run: the time law, the joints, the saturations; the path, the robot, the error, the metrics.
    ``bounded``: whether the run's scaler computed bounds (the titles name them only then)."""
    base = f"/runs/{name}"
    if bounded:
        xdot = f"xdot{f.unit('xdot')} (blue) and its bound xdot_max (red)"
        xddot = f"xddot{f.unit('xddot')} (blue), U_min (green), U_max (red)"
    else:
        xdot = f"xdot{f.unit('xdot')} (this scaler computes no bounds)"
        xddot = f"xddot{f.unit('xddot')} (no bounds)"
    plots = rrb.Grid(
        f.plot(f"{base}/timelaw", f"x and r{f.unit('x')} (x blue, r red)",
               contents=[f"{base}/timelaw/x", f"{base}/timelaw/r"]),
        f.plot(f"{base}/timelaw/xdot", xdot),
        f.plot(f"{base}/timelaw/xddot", xddot),
        f.plot(f"{base}/joints/tau", f"joint torques{f.unit('tau')} (thick: applied, light: command, grey: bounds)"),
        f.plot(f"{base}/joints/qdot", f"joint velocities{f.unit('qdot')} (grey: bounds)"),
        f.plot(f"{base}/saturation", "saturations, 1 = on (torque red, velocity orange, infeasible purple)"),
        grid_columns=3,
    )
    side: list[rrb.View | rrb.Container] = [rrb.Spatial3DView(origin=f"{base}/robot", name="robot")]
    if with_plane:
        side.insert(0, rrb.Spatial2DView(origin=f"{base}/plane",
                                         name="path in the plane (red: reference Gamma(x), blue: actual q)"))
    side.append(rrb.Vertical(
        f.plot(f"{base}/error", f"tracking error ||q_d - q||{f.unit('q')}"),
        rrb.TextDocumentView(origin=f"{base}/metrics", name="metrics"),
        row_shares=[1, 2],
    ))
    return rrb.Vertical(plots, rrb.Horizontal(*side), row_shares=[3, 2], name=name)


def _line(name: str, color: RGB, width: float, aggregation: str | None = None) -> rr.SeriesLines:
    return rr.SeriesLines(names=[name], colors=[list(color)], widths=[width], aggregation_policy=aggregation)


def compare_width(rank: int) -> float:
    """Line width in the compare tab of the run drawn ``rank``-th (0: first, at the bottom)."""
    return max(1.5, 3.5 - 0.75 * rank)


def _compare_tab(run_names: Sequence[str], own_r: Sequence[bool], f: _Frame,
                 log_error_range: tuple[float, float] | None) -> rrb.Container:
    """x and the tracking error (linear and log10) of every run, each in its colour, named after it.
    The legends sit where the paper's runs leave the plots empty: x is high at the right end,
    the errors are small at the start."""
    x_over: dict[str, Visualizer] = {}
    lin_over: dict[str, Visualizer] = {}
    log_over: dict[str, Visualizer] = {}
    x_contents: list[str] = []
    drawn = sorted(run_names)  # the order the viewer draws them in (path order)
    for k, n in enumerate(run_names):
        color = rgb(RUN_COLORS[k % len(RUN_COLORS)])
        width = compare_width(drawn.index(n))
        x_over[f"/runs/{n}/timelaw/x"] = _line(n, color, width).visualizer()
        x_contents.append(f"+ /runs/{n}/timelaw/x")
        if k > 0 and own_r[k]:
            x_over[f"/runs/{n}/timelaw/r"] = _line(f"r ({n})", color, 1.0).visualizer()
            x_contents.append(f"+ /runs/{n}/timelaw/r")
        # Max: zoomed out, a pixel shows the largest error in it, not the mean of its samples.
        lin_over[f"/runs/{n}/error"] = _line(n, color, width, "Max").visualizer()
        log_over[f"/runs/{n}/{ERROR_LOG10}"] = _line(n, color, width, "Max").visualizer()
    x_contents.append(f"+ {NOMINAL_R}")
    axis_log = None if log_error_range is None else rrb.ScalarAxis(range=log_error_range)
    return rrb.Vertical(
        f.plot("/runs", f"x of each run and r (black){f.unit('x')}", contents=x_contents, overrides=x_over,
               legend=rrb.PlotLegend(corner=rrb.Corner2D.RightBottom)),
        rrb.Horizontal(
            f.plot("/runs", f"tracking error ||q_d - q|| of each run{f.unit('q')}",
                   contents=[f"+ /runs/{n}/error" for n in run_names], overrides=lin_over,
                   legend=rrb.PlotLegend(corner=rrb.Corner2D.LeftTop)),
            f.plot("/runs", f"log10 of the tracking error of each run (-4 = 1e-4{f.unit('q')})",
                   contents=[f"+ /runs/{n}/{ERROR_LOG10}" for n in run_names], overrides=log_over,
                   legend=rrb.PlotLegend(corner=rrb.Corner2D.LeftTop), axis_y=axis_log),
        ),
        name="compare",
    )


def build_blueprint(run_names: Sequence[str], with_plane: bool = True, *, own_r: Sequence[bool] | None = None,
                    bounded: Sequence[bool] | None = None, t_show: float | None = None,
                    log_error_range: tuple[float, float] | None = None,
                    units: Units | None = None) -> rrb.Blueprint:
    """One tab per run, and (with more than one run) a last tab comparing them.

    ``own_r[k]``: whether run k's r differs from the first run's, which the compare tab
    draws from :data:`NOMINAL_R` (then it draws run k's too; default: none differs).
    ``bounded[k]``: whether run k's scaler computed bounds (default: all did).  ``t_show``: the time axes open on
    ``[0, t_show]`` s (default: the whole recording).  ``log_error_range``: the y range
    of the compare tab's log10 error plot.  ``units``: the units named in the titles.
    """
    f = _Frame(t_show, units)
    has = [True] * len(run_names) if bounded is None else [bool(b) for b in bounded]
    tabs = [_run_tab(n, with_plane, b, f) for n, b in zip(run_names, has)]
    if len(run_names) > 1:
        own = [False] * len(run_names) if own_r is None else [bool(v) for v in own_r]
        tabs.append(_compare_tab(run_names, own, f, log_error_range))
    return rrb.Blueprint(rrb.Tabs(*tabs), rrb.TimePanel(timeline=TIMELINE), collapse_panels=False)
