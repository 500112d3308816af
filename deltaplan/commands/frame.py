"""``deltaplan frame calibrate NAME --origin X,Y,Z --x-point X,Y,Z --xy-point X,Y,Z [-o FILE]``:
a work-object frame from three points touched with the TCP; ``deltaplan frame show FILE``: the
frames of a frames file (shared/frames.py)."""
from __future__ import annotations

import argparse
import math
from pathlib import Path

from shared.cli_options import add_out_option
from shared.errors import InputError


def _point(text: str) -> tuple[float, float, float]:
    """An argparse ``type``: ``X,Y,Z`` [m], three finite numbers."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not X,Y,Z in m: {text!r}") from None
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"not three finite numbers X,Y,Z in m: {text!r}")
    return values[0], values[1], values[2]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("frame")
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True)
    cal = verbs.add_parser("calibrate", help="a frame from three measured points (base coordinates, m)",
                           description="A work-object frame from three points touched with the TCP, in the "
                                       "base frame [m]: the frame's origin, a point on its +x axis, a point in "
                                       "its xy plane on the +y side. Prints the frame as a frames-file table "
                                       "and as a points file's '# frame:' line.")
    cal.add_argument("name", help="the frame's name (a letter, then letters, digits, _ or -)")
    cal.add_argument("--origin", type=_point, required=True, metavar="X,Y,Z", help="the frame's origin [m]")
    cal.add_argument("--x-point", type=_point, required=True, metavar="X,Y,Z", help="a point on its +x axis [m]")
    cal.add_argument("--xy-point", type=_point, required=True, metavar="X,Y,Z",
                     help="a point in its xy plane, on the +y side [m]")
    add_out_option(cal, metavar="FRAMES.toml", default=None,
                   help="also write the frame into this frames file (added, or replacing one of the same name)")
    cal.set_defaults(func=calibrate_cmd)
    show = verbs.add_parser("show", help="the frames of a frames file")
    show.add_argument("file", metavar="FRAMES.toml")
    show.set_defaults(func=show_cmd)


def calibrate_cmd(args: argparse.Namespace) -> int:
    from shared.frames import NAME, calibrate, parse_frames
    if not NAME.fullmatch(args.name) or args.name == "base":
        raise InputError(f"frame name {args.name!r}: a letter, then letters, digits, _ or - (at most 64), not 'base'")
    frame = calibrate(args.name, args.origin, args.x_point, args.xy_point)
    print(frame.toml(), end="")
    print(frame.line())
    if args.out:
        path = Path(args.out)
        kept = [f for f in (parse_frames(path.read_text(), str(path)) if path.exists() else ()) if f.name != frame.name]
        path.write_text("\n".join(f.toml() for f in [*kept, frame]))
        print(f"wrote {path} ({len(kept) + 1} frame{'s' if kept else ''})")
    return 0


def show_cmd(args: argparse.Namespace) -> int:
    from shared.frames import read_frames
    frames = read_frames(args.file)
    for f in frames:
        print(f"{f.name}: origin {f.x:.6g}, {f.y:.6g}, {f.z:.6g} m; rpy {math.degrees(f.rx):.6g}, "
              f"{math.degrees(f.ry):.6g}, {math.degrees(f.rz):.6g} deg")
    if not frames:
        print(f"{args.file}: no frames")
    return 0
