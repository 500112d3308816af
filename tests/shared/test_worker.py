"""The process's worker thread (shared.worker): pieces of a plan beside the caller's."""
from __future__ import annotations

import hashlib
import subprocess
import sys
import textwrap

from tests.conftest import REPO, child_env

#: plans the pick-and-place in process and prints a digest of every array and number of the
#: result, whether a worker pool was made, and how many threads the process has
_PLAN = textwrap.dedent("""
    import hashlib, threading
    import numpy as np
    from shared import worker
    from shared.config import load_robot
    from shared.settings import PlanSettings
    from deltaplan.pipeline import plan
    from shared.points import read_points
    r = plan(read_points("examples/pick_and_place.csv"), load_robot(), PlanSettings(v_max=0.05, a_max=0.2, j_max=0.4))
    h = hashlib.sha256()
    for x in (r.task.t, r.task.pos, r.task.vel, r.task.acc, r.task.jerk, r.joint.q, r.joint.dq, r.joint.ddq,
              r.joint.dddq, r.joint.m, r.joint.dm, r.joint.e):
        h.update(np.ascontiguousarray(x).tobytes())
    h.update(repr((r.report.duration, r.report.time_optimal_bound, sorted(r.report.peaks.items()))).encode())
    print(h.hexdigest(), worker._POOL is not None, threading.active_count())
""")


def _plan_in_child(**env: str) -> list[str]:
    out = subprocess.run([sys.executable, "-c", _PLAN], cwd=REPO, env=child_env(**env), capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


def test_the_worker_off_plans_the_same_numbers_inline():
    """DELTAPLAN_WORKER=0: no worker thread is made and every piece runs inline; the plan is the
    same bit for bit as with the worker always on (DELTAPLAN_WORKER=1), which does make one,
    and as the default (auto: on while a core is free, so either)."""
    on = _plan_in_child(DELTAPLAN_WORKER="1")
    off = _plan_in_child(DELTAPLAN_WORKER="0")
    auto = _plan_in_child()
    assert on[0] == off[0] == auto[0]
    assert on[1] == "True" and int(on[2]) == 2
    assert off[1] == "False" and int(off[2]) == 1


def test_auto_hands_work_over_only_while_a_core_is_free(monkeypatch):
    """Auto (the default): beside hands work over while the 1-minute load average is below the
    cores this process may use, else returns None (the caller runs it inline); True and False
    override the load."""
    from shared import worker
    monkeypatch.setattr(worker, "ENABLED", None)
    for load, want in ((0.0, True), (worker.CORES - 0.01, True), (worker.CORES, False), (40.0, False)):
        monkeypatch.setattr(worker.os, "getloadavg", lambda load=load: (load, load, load))
        assert worker.wanted() is want
        fut = worker.beside(int, "7")
        assert (fut is not None) is want and (fut is None or fut.result(timeout=60) == 7)
    monkeypatch.setattr(worker, "ENABLED", True)
    assert worker.wanted() and worker.beside(int, "3").result(timeout=60) == 3
    monkeypatch.setattr(worker, "ENABLED", False)
    monkeypatch.setattr(worker.os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    assert not worker.wanted() and worker.beside(int, "3") is None


def test_beside_is_none_inside_the_worker_and_runs_in_another_thread(monkeypatch):
    import threading

    from shared import worker
    monkeypatch.setattr(worker, "ENABLED", True)
    fut = worker.beside(lambda: (threading.get_ident(), worker.in_worker(), worker.beside(int, "7")))
    assert fut is not None
    ident, inside, nested = fut.result(timeout=60)
    assert ident != threading.get_ident() and inside and nested is None
    assert not worker.in_worker()
    err = worker.beside(hashlib.new, "no such hash")
    assert err is not None
    try:
        err.result(timeout=60)
    except ValueError as exc:                    # the worker's exception reaches the caller as it is
        assert "no such hash" in str(exc) or "unsupported" in str(exc)
    else:
        raise AssertionError("the worker's ValueError was lost")


def test_a_plan_while_the_interpreter_shuts_down_runs_inline():
    """After the interpreter began to shut down (an atexit handler) the pool takes no new work:
    beside returns None and a whole plan still completes, inline, with its bound."""
    code = textwrap.dedent("""
        import atexit
        from shared import worker
        worker.ENABLED = True
        assert worker.beside(int, "1").result() == 1          # the pool exists
        def late():
            import bench.plan as p
            from shared.settings import PlanSettings
            assert worker.beside(int, "2") is None
            r = p.plan_once(p.pick_and_place_text(), PlanSettings(**p.THESIS))
            print("late", r.report.ok, r.report.time_optimal_bound is not None)
        atexit.register(late)
    """)
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=child_env(), capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.split() == ["late", "True", "True"], (out.stdout, out.stderr)
