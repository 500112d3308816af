"""Pick targets fed live to a running stream (docs/streaming.md): a simulated conveyor.

Parts arrive on a belt moving along +y; each is seen by a "camera" at y = SEEN_Y and picked
where the belt will have carried it by the time the robot gets there.  The program starts at
the place position and waits there at rest (a ``follow`` stream); every part seen becomes an
``append`` of four points (above the part, down to it, up again, back above the place), planned
from rest at the program's end with every limit kept, while the robot moves.  An append the
planner refuses (a part beyond the robot's reach) is named and skipped; the motion goes on.

Against a running stack (``deltaplan up``, the gateway on its simulated PLC)::

    python examples/online_pick.py [--endpoint tcp/127.0.0.1:7447] [--picks 5] --yes

It prints each append's Effect (the stream sample from which it takes effect) and the ring's
fill as the robot moves; ``--yes`` confirms that the robot may move (no terminal prompt).
"""
from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass

from shared import bus
from shared.config import load_robot
from shared.errors import DeltaplanError
from shared.messages import Progress
from shared.points import PointTable, parse_points
from shared.settings import PlanSettings
from shared.stream_client import CommandRefused, StreamClient

#: the belt: its x [m], speed along +y [m/s], where a part is seen and its height [m]
BELT_X, BELT_SPEED, SEEN_Y, BELT_Z = 0.08, 0.02, -0.12, -1.46
#: the place position and the height above a part or the place the robot moves at [m]
PLACE, ABOVE = (-0.1, 0.05, -1.40), 0.05
#: the seconds between a part being seen and the robot reaching it (the belt carries it on)
LAG_S = 3.0
SETTINGS = PlanSettings(v_max=0.1, a_max=0.5, j_max=2.0)
HEADER = "name,x,y,z,rho,q4,q5\n"


@dataclass(frozen=True)
class Part:
    """A part on the belt: its number and where it was seen [m]."""

    number: int
    x: float
    y: float


def conveyor(count: int, period_s: float, jitter: float = 0.01) -> Iterator[Part]:
    """``count`` parts, one every ``period_s`` seconds (wall clock), a little off the belt's centre."""
    for k in range(count):
        if k:
            time.sleep(period_s)
        yield Part(k + 1, BELT_X + jitter * ((-1) ** k), SEEN_Y)


def pick_points(part: Part) -> PointTable:
    """The four points of one pick, where the belt will have carried the part after LAG_S."""
    y = part.y + BELT_SPEED * LAG_S
    px, py, pz = PLACE
    rows = [(f"above{part.number}", part.x, y, BELT_Z + ABOVE), (f"part{part.number}", part.x, y, BELT_Z),
            (f"up{part.number}", part.x, y, BELT_Z + ABOVE), (f"place{part.number}", px, py, pz)]
    return parse_points(HEADER + "".join(f"{n},{x:.4f},{yy:.4f},{z:.4f},0,0,0\n" for n, x, yy, z in rows))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    bus.add_endpoint_option(parser)
    parser.add_argument("--picks", type=int, default=5, help="parts to pick (default %(default)s)")
    parser.add_argument("--period", type=float, default=1.0, metavar="S",
                        help="seconds between two parts on the belt (default %(default)s)")
    parser.add_argument("--unreachable", action="store_true",
                        help="put one part beyond the robot's reach (its append is refused by name)")
    parser.add_argument("--yes", action="store_true", help="the robot may move (no prompt)")
    args = parser.parse_args(argv)
    if not args.yes:
        print("online_pick moves the robot of the running stack: give --yes", file=sys.stderr)
        return 2
    robot = load_robot()
    px, py, pz = PLACE
    start = parse_points(HEADER + f"home,{px},{py},{pz + 0.01},0,0,0\nplace0,{px},{py},{pz},0,0,0\n")
    ring = {"last": 0.0}

    def on_progress(p: Progress) -> None:
        now = time.monotonic()
        if p.ring is not None and now - ring["last"] > 0.5:
            ring["last"] = now
            print(f"  t = {p.t:7.3f} s, ring {p.ring.ahead} of {p.ring.capacity} samples ahead", flush=True)

    with bus.open_session(args.endpoint) as session, StreamClient(session, robot.name) as client:
        h = client.start(start, SETTINGS, follow=True, on_progress=on_progress)
        print(f"run {h.run}: moving after {h.first_window_s * 1e3:.0f} ms", flush=True)
        for part in conveyor(args.picks, args.period):
            if args.unreachable and part.number == 2:
                part = Part(part.number, 3.0, part.y)          # far off the belt: refused
            try:
                effect = h.append(pick_points(part))
                print(f"part {part.number}: {effect.detail} (from sample {effect.sample}, t = {effect.t:.3f} s)",
                      flush=True)
            except CommandRefused as exc:
                print(f"part {part.number}: not picked: {exc}", flush=True)
        h.close()
        try:
            out = h.wait(timeout=600)
        except DeltaplanError as exc:
            print(f"stream failed: {exc}", file=sys.stderr)
            return 1
    print(f"{out.status.state}: {out.status.detail}")
    return 0 if out.ok else 1


if __name__ == "__main__":
    sys.exit(main())
