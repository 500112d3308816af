"""Latency of `deltaplan submit` for the pick-and-place with the stack already up, against the
in-process plan in the same run (issue 4's aim: at most 30 ms more).

    python -m bench.submit [--count 15] [--with-recorder]

Starts `deltaplan up --only segmenter,timescaler,kinematics[,recorder]` on a free loopback port,
waits for `ready`, then times N plans through the bus (request put -> report received, as
`deltaplan submit` does, session already open) and N in-process plans (deltaplan.pipeline).
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

if __package__ in (None, ""):  # pragma: no cover - run as a script
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from shared import bus
from shared.config import load_robot
from shared.points import read_points
from shared.settings import PlanSettings

from deltaplan.client import submit_points
from deltaplan.pipeline import plan_points

ROOT = Path(__file__).resolve().parent.parent
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)


def _pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.submit", description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=15)
    ap.add_argument("--with-recorder", action="store_true", help="also run the recorder (it competes for CPU)")
    args = ap.parse_args(argv)
    robot = load_robot()
    points = read_points(ROOT / "examples" / "pick_and_place.csv")
    endpoint = f"tcp/127.0.0.1:{bus.free_port()}"
    only = "segmenter,timescaler,kinematics" + (",recorder" if args.with_recorder else "")
    with tempfile.TemporaryDirectory() as rec:
        up = subprocess.Popen([sys.executable, "-m", "deltaplan", "up", "--endpoint", endpoint, "--recordings", rec,
                               "--only", only], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                              cwd=str(ROOT))
        try:
            deadline = time.monotonic() + 60
            for line in up.stdout:  # type: ignore[union-attr]
                if line.strip() == "ready" or time.monotonic() > deadline:
                    break
            remote, local = [], []
            with bus.open_session(endpoint) as session:
                submit_points(session, points, THESIS, robot.name)  # warm up every stage
                for _ in range(args.count):
                    t0 = time.perf_counter()
                    submit_points(session, points, THESIS, robot.name)
                    remote.append(time.perf_counter() - t0)
                    t0 = time.perf_counter()
                    plan_points(points, robot, THESIS)
                    local.append(time.perf_counter() - t0)
        finally:
            up.terminate()
            up.wait(20)
    mr, ml = statistics.median(remote), statistics.median(local)
    print(f"pick-and-place, {args.count} plans each ({'with' if args.with_recorder else 'without'} the recorder):")
    print(f"  submit through the bus  median {mr * 1e3:7.1f} ms   p95 {_pct(remote, 0.95) * 1e3:7.1f} ms")
    print(f"  in process              median {ml * 1e3:7.1f} ms   p95 {_pct(local, 0.95) * 1e3:7.1f} ms")
    print(f"  bus overhead            median {(mr - ml) * 1e3:7.1f} ms   (aim: at most 30 ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
