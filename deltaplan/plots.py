"""PNG figures of a plan (thesis Fig. 3.13) with the limits the checks hold and the report's
violations marked:

* ``path.png``: the path coloured by TCP speed, a red x at every violation's sample (the checks
  without a curve of their own, reach, singular, not_evaluated, workzone and strict, labelled);
* ``tcp.png``: TCP speed, acceleration and jerk (the magnitudes the checks compare) with the
  limit of each segment as a dashed step (``shared.trajectory_check.tcp_limit_table``) and the
  segment boundaries;
* ``joints.png``: joint position, velocity, acceleration and jerk of every axis, the rates of A5
  on its shaft v5 as the checks see them (``shared.kinematics.axis_space``), each as a fraction
  of the band it is checked in (``shared.checks.joint_limit_band``): the dashed lines at -1 and
  +1 are every axis's limits, whose values each row names.

Each violation of the report is a red dot at its (t, value) on the panel of its check and axis
(:func:`panel_of`), the first :data:`LABELS` of a panel with a short label; every figure's title
says how many violations the plan has.

Drawn on matplotlib's Agg canvas without pyplot, in a fixed layout with the legends beside the
axes: no second drawing pass for a tight bounding box and no search of the data for the best
legend place, which took most of the 1.4 s the three figures used to take (bench.startup).
Every Axes costs 10-15 ms of tick and text layout, so the joints are four panels, not one per
axis and quantity (twenty: 0.2 s more), and a panel above the bottom one draws no time axis of
its own; matplotlib is imported and the figures drawn with the cyclic garbage collector off
(:func:`write_plots`)."""
from __future__ import annotations

import gc
import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shared import kinematics as kin
from shared.checks import AXIS_NAMES, joint_limit_band
from shared.config import RobotConfig
from shared.joint_trajectory import JointTrajectory
from shared.plural import plural
from shared.report import CheckName, Report, Violation
from shared.trajectory import TcpTrajectory
from shared.trajectory_check import tcp_limit_table

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

DPI = 110
#: the most samples the 3D scatter of the path draws (every violation's sample besides); the
#: figure is 770 px wide, so the dots of 3000 samples still touch along the path
PATH_SAMPLES = 3000
#: zlib level of the PNG files: 1 writes them about 4 times faster than the default 6, ~1.3x larger
PNG = {"compress_level": 1}
#: the most violations of one panel that get a text label (every one gets its dot)
LABELS = 3
#: the TCP checks in the rows of tcp.png: (check, y label)
TCP_ROWS: tuple[tuple[CheckName, str], ...] = (
    (CheckName.TCP_VELOCITY, "TCP speed [m/s]"),
    (CheckName.TCP_ACCELERATION, "TCP acceleration [m/s^2]"),
    (CheckName.TCP_JERK, "TCP jerk [m/s^3]"))
#: the joint checks in the rows of joints.png: (check, JointTrajectory field, y label); the
#: rates are taken in axis space (column 5 the A5 shaft v5), the position of q1..q5 itself
JOINT_ROWS: tuple[tuple[CheckName, str, str], ...] = (
    (CheckName.JOINT_POSITION, "q", "position [rad]"),
    (CheckName.JOINT_VELOCITY, "dq", "velocity [rad/s]"),
    (CheckName.JOINT_ACCELERATION, "ddq", "acceleration [rad/s^2]"),
    (CheckName.JOINT_JERK, "dddq", "jerk [rad/s^3]"))
_VIOLATION: dict[str, Any] = {"color": "red", "marker": "o", "ms": 5, "ls": "none", "zorder": 5}
_LIMIT: dict[str, Any] = {"color": "black", "ls": "--", "lw": 0.8, "alpha": 0.7}


@contextmanager
def _gc_off() -> Iterator[None]:
    """The cyclic garbage collector off inside (matplotlib's import and figures make some
    100,000 objects and no garbage worth a pass: the collector's passes over them were a tenth
    of the time); on again after, as it was."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _figure(width: float, height: float) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, pil_kwargs=PNG)
    return path


def title(what: str, report: Report) -> str:
    """A figure's title: ``what``, and with violations ``: N violations`` (the report's count;
    ``, the first M marked`` when it lists fewer)."""
    n = max(report.violation_count, len(report.violations))
    if not n:
        return what
    listed = "" if n == len(report.violations) else f", the first {len(report.violations)} marked"
    return f"{what}: {plural(n, 'violation')}{listed}"


def panel_of(v: Violation) -> tuple[str, CheckName | None, int | None]:
    """Where a violation is marked: ``("tcp", check, None)`` on the row of its TCP check,
    ``("joints", check, axis)`` on the panel of its joint check and axis (0..4), ``("path",
    None, None)`` the checks without a curve of their own (reach, singular, not_evaluated,
    workzone, strict) on the path only."""
    if v.check in (CheckName.TCP_VELOCITY, CheckName.TCP_ACCELERATION, CheckName.TCP_JERK):
        return "tcp", v.check, None
    if v.check in (c for c, _f, _l in JOINT_ROWS) and v.axis in AXIS_NAMES:
        return "joints", v.check, AXIS_NAMES.index(v.axis)
    return "path", None, None


def violation_label(v: Violation) -> str:
    """The short label beside a violation's dot: axis, value and the bound it passes
    (``a2 3.41 > 3``, ``a1 -1.05 < -1``, TCP ``0.121 > 0.1``), or for a check without a curve
    its name (the work zone's box: ``E in conveyor``)."""
    where, _check, _axis = panel_of(v)
    if where == "path":
        return v.axis if v.check is CheckName.WORKZONE else v.check.value.replace("_", " ")
    bound = v.limit if v.check is CheckName.JOINT_POSITION else math.copysign(abs(v.limit), v.value)
    name = "" if where == "tcp" else f"{v.axis} "
    return f"{name}{v.value:.3g} {'>' if v.value > bound else '<'} {bound:.3g}"


def _mark(ax: Axes, found: list[Violation], y: list[float] | None = None) -> None:
    """The violations of one panel: a dot each at (t, value) (``y``: where the panel draws each
    value), the first LABELS labelled."""
    if not found:
        return
    y = [v.value for v in found] if y is None else y
    ax.plot([v.t for v in found], y, gid="violations", **_VIOLATION)
    for v, at in list(zip(found, y))[:LABELS]:
        ax.annotate(violation_label(v), (v.t, at), xytext=(4, 4), textcoords="offset points",
                    fontsize=7, color="red", gid="violation-label")


def _steps(t: np.ndarray, limit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A per-sample limit (N,) as the corners of a ``steps-post`` line: the value at t[0] and at
    every sample where it changes, held to t[-1]."""
    if not t.size:
        return t, limit
    k = np.concatenate([[0], np.flatnonzero(np.diff(limit)) + 1, [t.size - 1]])
    return t[k], limit[k]


def path_figure(task: TcpTrajectory, report: Report) -> Figure:
    """path.png: the TCP path (at most PATH_SAMPLES dots) coloured by speed, a red x at every
    violation's sample, the checks without a curve of their own labelled."""
    from matplotlib.ticker import MaxNLocator

    speed = np.linalg.norm(task.vel, axis=1)
    inside = [v for v in report.violations if 0 <= v.sample < task.samples]
    bad = np.array(sorted({v.sample for v in inside}), dtype=int)
    fig = _figure(7, 6)
    fig.subplots_adjust(left=0.0, right=0.9, bottom=0.03, top=0.95)
    ax: Any = fig.add_subplot(projection="3d")
    k = np.arange(0, task.samples, max(1, math.ceil(task.samples / PATH_SAMPLES)))
    sc = ax.scatter(task.pos[k, 0], task.pos[k, 1], task.pos[k, 2], c=speed[k], s=2, cmap="viridis")
    if len(bad):
        ax.scatter(task.pos[bad, 0], task.pos[bad, 1], task.pos[bad, 2], c="red", s=40, marker="x",
                   label="violation", gid="violations")
        ax.legend(loc="upper left")
    for v in [v for v in inside if panel_of(v)[0] == "path"][:LABELS]:
        p = task.pos[v.sample]
        ax.text(p[0], p[1], p[2], " " + violation_label(v), fontsize=7, color="red", gid="violation-label")
    fig.colorbar(sc, ax=ax, shrink=0.7, pad=0.12, label="TCP speed [m/s]")
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(5))
    ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_zlabel("z [m]", labelpad=14)
    fig.suptitle(title("TCP path", report))
    return fig


def tcp_figure(task: TcpTrajectory, report: Report, robot: RobotConfig) -> Figure:
    """tcp.png: TCP speed, acceleration (|a| and its tangential part) and jerk over t, each with
    the limit it is checked against as a dashed step (each segment's own), the segment
    boundaries as grey lines and the TCP violations marked."""
    speed = np.linalg.norm(task.vel, axis=1)
    table = tcp_limit_table(task, robot)
    fig = _figure(9, 7.5)
    fig.subplots_adjust(left=0.1, right=0.83, bottom=0.07, top=0.94, hspace=0.12)
    axes = fig.subplots(len(TCP_ROWS), 1, sharex=True)
    values = (speed, np.linalg.norm(task.acc, axis=1), np.linalg.norm(task.jerk, axis=1))
    starts = [s.t_start for s in report.segments]
    for row, ((check, label), ax, value) in enumerate(zip(TCP_ROWS, axes, values)):
        ax.plot(task.t, value, lw=1.0, label="|a|" if check is CheckName.TCP_ACCELERATION else None)
        if check is CheckName.TCP_ACCELERATION:
            tangent = np.einsum("ij,ij->i", task.acc, task.vel) / np.maximum(speed, 1e-12)
            ax.plot(task.t, tangent, "--", lw=0.8, label="tangential")
        x, y = _steps(task.t, table[task.segment, row])
        ax.plot(x, y, drawstyle="steps-post", gid="limit", label="limit", **_LIMIT)
        if starts:
            ax.vlines(starts, 0, 1, transform=ax.get_xaxis_transform(), color="grey", lw=0.5)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if ax is not axes[-1]:
            ax.xaxis.set_visible(False)         # the time axis is the bottom row's (shared)
        _mark(ax, [v for v in report.violations if panel_of(v)[1] is check])
    axes[1].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title("TCP speed, acceleration and jerk (dashed: limits; grey: segment boundaries)", report))
    return fig


def fraction_of_band(x: np.ndarray | float, lo: float, hi: float) -> np.ndarray:
    """A joint quantity as joints.png draws it: ``(x - mid) / half`` of its band [lo, hi]
    (:func:`shared.checks.joint_limit_band`), so the band's ends are -1 and +1 for every axis;
    for a rate (lo = -limit) that is x / limit."""
    return (np.asarray(x) - (hi + lo) / 2) / ((hi - lo) / 2)


def band_words(check: CheckName, lo: np.ndarray, hi: np.ndarray, unit: str) -> str:
    """The limits of one joint check in words, the axes of equal ones together:
    ``a1, a2, a3 -1..1.2; a4 -6.283..6.283; a5 -1.571..1.571 rad`` for positions,
    ``a1, a2, a3 ±3; a4 ±5; a5 shaft ±78 rad/s`` for a rate."""
    groups: dict[str, list[str]] = {}
    for i, name in enumerate(AXIS_NAMES):
        if check is CheckName.JOINT_POSITION:
            groups.setdefault(f"{lo[i]:.4g}..{hi[i]:.4g}", []).append(name)
        else:
            groups.setdefault(f"\u00b1{hi[i]:.4g}", []).append("a5 shaft" if i == 4 else name)
    return "; ".join(f"{', '.join(names)} {band}" for band, names in groups.items()) + f" {unit}"


def joints_figure(joint: JointTrajectory, report: Report, robot: RobotConfig) -> Figure:
    """joints.png: position, velocity, acceleration and jerk (rows) of the five axes over t, the
    rates of A5 on its shaft v5 (as checked).  Their limits are a hundred times apart (A1 3 rad/s,
    the A5 shaft 78 rad/s), so each axis is drawn as :func:`fraction_of_band` of the band it is
    checked in: the dashed lines at -1 and +1 are every axis's limits, each axis's in the legend
    (in the row's unit), and a violation's dot sits where its value is (its label in the unit)."""
    fig = _figure(10, 9)
    fig.subplots_adjust(left=0.09, right=0.88, bottom=0.06, top=0.93, hspace=0.15)
    axes = fig.subplots(len(JOINT_ROWS), 1, sharex=True)
    ends = np.array([joint.t[0], joint.t[-1]] if joint.t.size else [0.0, 1.0])
    for (check, field, label), ax in zip(JOINT_ROWS, axes):
        x = getattr(joint, field)
        if check is not CheckName.JOINT_POSITION:
            x = kin.axis_space(x, robot)
        lo, hi = joint_limit_band(robot, check)
        for i, name in enumerate(AXIS_NAMES):
            ax.plot(joint.t, fraction_of_band(x[:, i], lo[i], hi[i]), lw=0.8, color=f"C{i}",
                    label=name if check is CheckName.JOINT_POSITION else None)
        ax.plot(np.concatenate([ends, [np.nan], ends]), [-1, -1, np.nan, 1, 1], gid="limit", **_LIMIT)
        ax.set_ylabel(f"{label.split(' [')[0]} / limit")
        ax.set_yticks([-1.0, 0.0, 1.0])
        if ax is not axes[-1]:
            ax.xaxis.set_visible(False)         # the time axis is the bottom row's (shared)
        ax.text(0.0, 1.01, "limits: " + band_words(check, lo, hi, label[label.index("[") + 1:-1]),
                transform=ax.transAxes, fontsize=7, va="bottom", gid="limits")
        found = [v for v in report.violations if panel_of(v)[1] is check]
        _mark(ax, found, [float(fraction_of_band(v.value, lo[i], hi[i]))
                          for v, i in ((v, AXIS_NAMES.index(v.axis)) for v in found)])
    fig.legend(loc="upper left", bbox_to_anchor=(0.885, 0.94), fontsize=8)
    axes[0].set_ylabel("position in its range")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title("Joints as a fraction of their limits (dashed: the limits; A5's rates on its shaft)",
                       report))
    return fig


def write_plots(outdir: str | Path, task: TcpTrajectory, joint: JointTrajectory, report: Report,
                robot: RobotConfig) -> list[Path]:
    """path.png, tcp.png and joints.png of a plan into ``outdir`` (the plan's files are there:
    it exists); returns their paths.  Any plan, one that breaks a limit too: its violations are
    what the figures mark."""
    out = Path(outdir)
    with _gc_off():
        return [_save(path_figure(task, report), out / "path.png"),
                _save(tcp_figure(task, report, robot), out / "tcp.png"),
                _save(joints_figure(joint, report, robot), out / "joints.png")]
