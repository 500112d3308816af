"""50 runs at once through the running stack (`deltaplan up --only recorder,segmenter,
timescaler,kinematics` on a free port): every run ends in a result or a named error, none is
lost or answered twice (a monitor counts the messages of every run per kind), each is recorded
(an MCAP file per run that reads back with its report or error).  bench/load.py is the same
harness with a printed report (latency percentiles)."""
from collections import Counter

import pytest

from shared.config import load_robot
from shared.points import parse_points, read_points
from shared.settings import PlanSettings

from bench.load import GOOD_RUN, check_recordings, run_load, stack
from tests.conftest import example

ROBOT = load_robot()
RUNS = 50
GOOD = read_points(example("pick_and_place.csv"))
# the last point has a blend radius: the segmenter refuses it (a named RemoteError)
BAD = parse_points("name,x,y,z,rho,q4,q5\nA,0,0,-1.4,0,0,0\nB,0.1,0,-1.4,0.02,0,0\n")


@pytest.fixture(scope="module")
def running(tmp_path_factory):
    rec = tmp_path_factory.mktemp("load") / "rec"
    with stack(rec, log=rec.parent / "up.log") as (endpoint, _proc):
        yield endpoint, rec


def test_50_concurrent_runs_none_lost_none_twice_each_recorded(running):
    endpoint, rec = running
    tables = [BAD if i % 10 == 9 else GOOD for i in range(RUNS)]   # 45 good, 5 refused
    result = run_load(endpoint, runs=RUNS, sessions=2, points=tables, settings=PlanSettings(),
                      robot=ROBOT.name, stage_timeout=90.0)
    kinds = Counter(o.kind for o in result.outcomes)
    assert kinds == {"ok": 45, "remote": 5}, [(o.kind, o.detail) for o in result.outcomes
                                              if o.kind not in ("ok", "remote")]
    for i, o in enumerate(result.outcomes):
        if o.kind == "remote":
            assert tables[i] is BAD and o.stage == "segmenter" and "last point" in o.detail
            assert result.counts[o.run] == {"request": 1, "error": 1}
        else:
            assert result.counts[o.run] == GOOD_RUN
    assert result.problems == []
    assert check_recordings(rec, ROBOT.name, result) == []
    pc = result.percentiles()
    print(f"\n50 runs: p50 {pc['p50']:.2f} s, p95 {pc['p95']:.2f} s, max {pc['max']:.2f} s, "
          f"wall {result.wall:.2f} s")
    assert pc["max"] < 90.0
