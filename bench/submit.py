"""Latency of `deltaplan submit` for the pick-and-place with the stack already up, against the
in-process plan in the same run (issue 12's aim: at most 10 ms more), and where the difference goes.

    python -m bench.submit [--count 15] [--with-recorder]

Starts `deltaplan up --only segmenter,timescaler,kinematics[,recorder]` on a free loopback port,
waits for `ready`, then times N plans through the bus (request put -> report received, as
`deltaplan submit` does, session already open) and N in-process plans (deltaplan.pipeline).

The breakdown: each hop's own work, timed in this process with the very functions the stages
run (shared.messages encode / decode, each stage's ``handle``), the median of N; what is left of
the bus time is the transport (put, the router, get, and the scheduling of four processes on a
shared machine).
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
from shared.client import submit_points
from shared.config import load_robot
from shared.plan_messages import PlanRequest
from shared.points import PointTable, read_points
from shared.registry import decode
from shared.settings import PlanSettings

from bench import summary
from deltaplan.pipeline import plan_points
from services.kinematics import service as kinematics
from services.segmenter import service as segmenter
from services.timescaler import service as timescaler

ROOT = Path(__file__).resolve().parent.parent
THESIS = PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4)


def _pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]


def _timed(fn) -> tuple[float, object]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def hops(points: PointTable, settings: PlanSettings, robot) -> list[tuple[str, str, float]]:
    """``(hop, what, seconds)`` of each step of one plan through the bus but the transport: the
    client's encode, each stage's decode, work and encode, the client's decode of what it waits
    for (segments, task, joint, report), timed in process with the functions the stages run."""
    env = dict(run="20260101T000000000Z-000000", robot=robot.name, source="bench")
    out: list[tuple[str, str, float]] = []
    req = PlanRequest.of(points, settings).with_envelope(**env)
    sec, wire = _timed(req.to_msgpack)
    out.append(("client", f"encode the request ({len(wire):,} B)", sec))
    payloads: list[bytes] = []
    for name, stage in (("segmenter", segmenter), ("timescaler", timescaler), ("kinematics", kinematics)):
        sec, msg = _timed(lambda w=wire: decode(w))
        out.append((name, "decode its input", sec))
        sec, result = _timed(lambda m=msg, st=stage: st.handle(m, robot))
        out.append((name, "its own work (handle)", sec))
        results = [r.with_envelope(**env) for r in (result if isinstance(result, list) else [result])]
        sec, wires = _timed(lambda rs=results: [r.to_msgpack() for r in rs])
        out.append((name, f"encode its output ({' + '.join(f'{len(w):,}' for w in wires)} B)", sec))
        payloads += wires
        wire = wires[0]
    sec, _ = _timed(lambda: [decode(w) for w in payloads])
    out.append(("client", "decode segments, task, joint, report", sec))
    return out


STAGES = ("segmenter", "timescaler", "kinematics")
STEPS = ("decode_ns", "work_ns", "encode_ns", "publish_ns")


def stage_spent(session, robot: str) -> dict[str, dict[str, int]]:
    """Each stage's counters (shared.service: runs handled and ns spent on each step so far)."""
    return {a.service: dict(a.counters) for a in bus.query_alive(session, robot, timeout=2.0)
            if a.service in STAGES}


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
            remote, local, passes = [], [], []
            with bus.open_session(endpoint) as session:
                submit_points(session, points, THESIS, robot.name)  # warm up every stage
                hops(points, THESIS, robot)
                before = stage_spent(session, robot.name)
                for _ in range(args.count):      # interleaved: each figure under the same load
                    t0 = time.perf_counter()
                    submit_points(session, points, THESIS, robot.name)
                    remote.append(time.perf_counter() - t0)
                    t0 = time.perf_counter()
                    plan_points(points, robot, THESIS)
                    local.append(time.perf_counter() - t0)
                    passes.append(hops(points, THESIS, robot))
                after = stage_spent(session, robot.name)
        finally:
            up.terminate()
            up.wait(20)
    mr, ml = statistics.median(remote), statistics.median(local)
    print(f"pick-and-place, {args.count} plans each ({'with' if args.with_recorder else 'without'} the recorder):")
    print(f"  submit through the bus  median {mr * 1e3:7.1f} ms   p95 {_pct(remote, 0.95) * 1e3:7.1f} ms")
    print(f"  in process              median {ml * 1e3:7.1f} ms   p95 {_pct(local, 0.95) * 1e3:7.1f} ms")
    print(f"  bus overhead            median {(mr - ml) * 1e3:7.1f} ms   (aim: at most 10 ms)")
    per_plan = {st: {k: (after.get(st, {}).get(k, 0) - before.get(st, {}).get(k, 0)) / args.count / 1e9
                     for k in (*STEPS, "handled")} for st in STAGES}
    print("each stage, measured in the stage (its Alive counters, mean of the plans above) [ms]:")
    print(f"  {'stage':<11}{'decode':>9}{'work':>9}{'encode':>9}{'put':>9}")
    for st in STAGES:
        d = per_plan[st]
        print(f"  {st:<11}" + "".join(f"{d[k] * 1e3:9.2f}" for k in STEPS)
              + ("" if round(d["handled"] * 1e9) == 1 else f"   ({d['handled'] * 1e9:.2f} runs a plan?)"))
    in_stages = sum(per_plan[st][k] for st in STAGES for k in STEPS)
    steps = [(h, w, statistics.median(p[k][2] for p in passes)) for k, (h, w, _s) in enumerate(passes[0])]
    print("the same steps timed in this process (the stages' functions, median, interleaved with the plans):")
    for hop, what, sec in steps:
        print(f"  {hop:<10} {what:<52} {sec * 1e3:7.2f} ms")
    client = sum(sec for h, _w, sec in steps if h == "client")
    transport = mr - in_stages - client
    check = per_plan["kinematics"]["work_ns"]
    codec = client + sum(per_plan[st][k] for st in STAGES for k in ("decode_ns", "encode_ns"))
    put = sum(per_plan[st]["publish_ns"] for st in STAGES)
    print(f"bus time {mr * 1e3:.1f} ms = in the stages {in_stages * 1e3:.1f} ms + the client's encode and "
          f"decode {client * 1e3:.1f} ms + the rest, routing and waiting (the router, the Zenoh threads, "
          f"four processes on a shared machine) {transport * 1e3:.1f} ms")
    print(f"the in-process plan checks the plan once; through the bus the kinematics stage checks the "
          f"timescaler's task again: {check * 1e3:.1f} ms of the overhead")
    summary.record("bus", f"{(mr - ml) * 1e3:.0f} ms ({mr * 1e3:.0f} - {ml * 1e3:.0f} ms)", mr - ml <= 0.010,
                   f"the kinematics stage's check of the task again {check * 1e3:.0f} ms, encode / decode "
                   f"{codec * 1e3:.1f} ms, puts {put * 1e3:.1f} ms, routing and waiting {transport * 1e3:.0f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
