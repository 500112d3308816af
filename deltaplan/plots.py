"""PNG figures of a plan (thesis Fig. 3.13): the path coloured by TCP speed, TCP speed and
acceleration with the segment boundaries, joint positions and velocities.

Drawn on matplotlib's Agg canvas without pyplot, in a fixed layout with the legends beside the
axes: no second drawing pass for a tight bounding box and no search of the data for the best
legend place, which took most of the 1.4 s the three figures used to take (bench.startup)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from shared.joint_trajectory import JointTrajectory
from shared.report import Report
from shared.trajectory import TcpTrajectory

DPI = 110
#: the most samples the 3D scatter of the path draws (every violation's sample besides); the
#: figure is 770 px wide, so the dots of 3000 samples still touch along the path
PATH_SAMPLES = 3000
#: zlib level of the PNG files: 1 writes them about 4 times faster than the default 6, ~1.3x larger
PNG = {"compress_level": 1}


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, pil_kwargs=PNG)
    return path


def write_plots(outdir: str | Path, task: TcpTrajectory, joint: JointTrajectory, report: Report) -> list[Path]:
    from matplotlib.ticker import MaxNLocator

    out = Path(outdir)
    paths = []
    speed = np.linalg.norm(task.vel, axis=1)
    bad = np.array(sorted({v.sample for v in report.violations if 0 <= v.sample < task.samples}), dtype=int)

    fig = _figure(7, 6)
    fig.subplots_adjust(left=0.0, right=0.9, bottom=0.03, top=0.97)
    ax = fig.add_subplot(projection="3d")
    k = np.arange(0, task.samples, max(1, math.ceil(task.samples / PATH_SAMPLES)))
    sc = ax.scatter(task.pos[k, 0], task.pos[k, 1], task.pos[k, 2], c=speed[k], s=2, cmap="viridis")
    if len(bad):
        ax.scatter(task.pos[bad, 0], task.pos[bad, 1], task.pos[bad, 2], c="red", s=40, marker="x",
                   label="violation")
        ax.legend(loc="upper left")
    fig.colorbar(sc, ax=ax, shrink=0.7, pad=0.12, label="TCP speed [m/s]")
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(5))
    ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_zlabel("z [m]", labelpad=14)
    ax.set_title("TCP path")
    paths.append(_save(fig, out / "path.png"))

    fig = _figure(9, 6)
    fig.subplots_adjust(left=0.1, right=0.83, bottom=0.09, top=0.94, hspace=0.12)
    axes = fig.subplots(2, 1, sharex=True)
    axes[0].plot(task.t, speed)
    axes[0].set_ylabel("TCP speed [m/s]")
    axes[1].plot(task.t, np.linalg.norm(task.acc, axis=1), label="|a|")
    tangent = np.einsum("ij,ij->i", task.acc, task.vel) / np.maximum(speed, 1e-12)
    axes[1].plot(task.t, tangent, "--", label="tangential")
    axes[1].set_ylabel("TCP acceleration [m/s^2]")
    axes[1].set_xlabel("t [s]")
    axes[1].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
    for a in axes:
        for s in report.segments:
            a.axvline(s.t_start, color="grey", lw=0.5)
        a.grid(alpha=0.3)
    axes[0].set_title("TCP speed and acceleration (lines: segment boundaries)")
    paths.append(_save(fig, out / "tcp.png"))

    fig = _figure(9, 6)
    fig.subplots_adjust(left=0.1, right=0.88, bottom=0.09, top=0.97, hspace=0.12)
    axes = fig.subplots(2, 1, sharex=True)
    for i in range(5):
        axes[0].plot(joint.t, joint.q[:, i], label=f"q{i + 1}")
        axes[1].plot(joint.t, joint.dq[:, i], label=f"dq{i + 1}")
    axes[0].set_ylabel("joint position [rad]")
    axes[1].set_ylabel("joint velocity [rad/s]")
    axes[1].set_xlabel("t [s]")
    for a in axes:
        a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
        a.grid(alpha=0.3)
    paths.append(_save(fig, out / "joints.png"))
    return paths
