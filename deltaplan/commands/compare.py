"""``deltaplan compare PLANNED.csv MEASURED.csv [-o report.json]``: align a measured point cloud
(a laser tracker's, in its own frame, x,y,z columns, any count and timing, no correspondences)
to the planned path (``trajectory.csv``: x,y,z and optionally segment) by a best-fit rigid
transform, and report the deviations.  See :mod:`deltaplan.compare` for the method."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from shared.cli_options import add_robot_option, robot_from_args
from shared.csvio import Table, read_table, write_table
from shared.errors import InputError
from shared.plural import plural

from deltaplan.compare import align, deviation_report, unit_warning


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare")
    p.add_argument("planned", metavar="PLANNED.csv", help="planned path: x,y,z [m] (+ segment), "
                                                          "e.g. trajectory.csv of a plan")
    p.add_argument("measured", metavar="MEASURED.csv", help="measured points: x,y,z columns")
    p.add_argument("-o", "--out", metavar="report.json", default=None,
                   help="write the deviations and the transform as JSON")
    p.add_argument("--aligned", metavar="FILE.csv", default=None,
                   help="also write the measured points in the planned frame with their deviation")
    p.add_argument("--scale", type=float, default=1.0, metavar="F",
                   help="multiply the measured coordinates by F first (0.001 for mm; default 1)")
    p.add_argument("--max-iter", type=int, default=300, metavar="N",
                   help="ICP iterations at most (default 300)")
    add_robot_option(p, help="robot config (TOML) whose work zone tells a measurement in "
                             "millimetres; default: the shipped CIIRC RL5-1450")
    p.set_defaults(func=run)


def _xyz(path: str, what: str) -> tuple[np.ndarray, Table]:
    table = read_table(path)
    table.require("x", "y", "z")
    pts = np.column_stack([table.floats(c) for c in "xyz"])
    if len(pts) < 3:
        raise InputError(f"{what} needs at least 3 points, has {len(pts)}", path=path)
    return pts, table


def _segment_names(planned: str) -> dict[int, str]:
    """Segment names from the report.json next to a plan's trajectory.csv, if there is one."""
    report = Path(planned).with_name("report.json")
    try:
        data = json.loads(report.read_text())
        return {int(s["index"]): str(s["name"]) for s in data.get("segments", [])}
    except (OSError, ValueError, KeyError, TypeError):
        return {}


def run(args: argparse.Namespace) -> int:
    planned, ptable = _xyz(args.planned, "the planned path")
    measured, _ = _xyz(args.measured, "the measurement")
    if not args.scale > 0:
        raise InputError(f"--scale must be positive, got {args.scale:g}")
    measured = measured * args.scale
    zone = robot_from_args(args).workzone
    warning = unit_warning(measured, planned, 2.0 * zone.sphere_radius)
    if warning:
        print(f"warning: {warning}", file=sys.stderr)
    segment = ptable.floats("segment") if ptable.has("segment") else None
    alignment = align(planned, measured, max_iter=args.max_iter)
    names = _segment_names(args.planned) if segment is not None else {}
    rep = deviation_report(alignment, segment, names)
    rep["planned"] = {"file": str(args.planned), "points": int(len(planned))}
    rep["measured"] = {"file": str(args.measured), "points": int(len(measured)),
                       "scale": args.scale}
    tr = rep["transform"]
    print(f"aligned {plural(rep['points'], 'measured point')} to "
          f"{plural(len(planned), 'planned sample')}: "
          f"rotation {tr['rotation_angle_deg']:.4f} deg, translation "
          f"({', '.join(f'{v * 1000:.3f}' for v in tr['t'])}) mm; ICP "
          f"{plural(rep['icp']['iterations'], 'iteration')}{'' if rep['icp']['converged'] else ' (not converged)'}")
    print(f"deviation: max {rep['max'] * 1000:.4f} mm, RMS {rep['rms'] * 1000:.4f} mm, "
          f"95 % {rep['p95'] * 1000:.4f} mm")
    for s in rep.get("segments", []):
        label = s.get("name", f"segment {s['segment']}")
        print(f"  {label:<28} {plural(s['points'], 'point'):>13}  max {s['max'] * 1000:.4f} mm  "
              f"RMS {s['rms'] * 1000:.4f} mm")
    if args.out:
        Path(args.out).write_text(json.dumps(rep, indent=2) + "\n")
        print(f"wrote {args.out}")
    if args.aligned:
        moved = alignment.apply(measured)
        write_table(args.aligned, ["x", "y", "z", "deviation"],
                    [moved[:, 0], moved[:, 1], moved[:, 2], alignment.residuals])
        print(f"wrote {args.aligned}")
    return 0
