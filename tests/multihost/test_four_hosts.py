"""deltaplan across four hosts (network namespaces joined by a switch: tests/multihost/_netns.py),
over plain TCP and over mutual TLS with the access policy on (tests/multihost/conftest.py): the
operator host plans, uploads, executes and the cell host records; a cut of the planning and cell
hosts' links in the middle of an execution ends the run with a named outcome, the PLC finishes
or stops on its own, and after the links return the services are usable again within seconds
(the figure is printed) and the next run succeeds.  Skipped, with the reason, where network
namespaces cannot be made (not root, no ``ip``)."""
from __future__ import annotations

import json
import re
import time

from tests.conftest import PY, wait_until
from tests.multihost.conftest import (
    CELL,
    CUT_S,
    EXAMPLES,
    PLANNING,
    SERVICES,
    kinds_recorded,
)

#: a short motion (1.6 s planned, 0.4 s on the PLC at TIME_SCALE 4) and a longer one (10.3 s,
#: 2.6 s) to cut the links in the middle of
SHORT = str(EXAMPLES / "adept_cycle.csv")
LONG = str(EXAMPLES / "pick_and_place.csv")
#: what the recording of a run planned, uploaded and executed holds at least
RECORDED = {"request", "segments", "task", "joint", "report", "upload", "execute", "status", "trace"}
#: the bound asserted on the time from the links' return to every service answering again [s]
#: (aim 3 s, docs/reliability.md; the measured figure is printed)
USABLE_WITHIN_S = 6.0


def _run_id(stdout: str) -> str:
    m = re.search(r"^run (\S+): planned through the bus", stdout, re.M)
    assert m, stdout
    return m.group(1)


def _submit_and_check(dep, name: str, points: str = SHORT) -> str:
    """Plan, upload and execute ``points`` from the operator host; the run's id once the
    recording on the cell host holds it all."""
    out = dep.out(name)
    done = dep.deltaplan("submit", points, "--out", str(out), "--upload", "--execute")
    assert done.returncode == 0, f"{dep.transport}: {done.stdout}\n{done.stderr}"
    assert "executed:" in done.stdout and (out / "trace.csv").is_file(), done.stdout
    run = _run_id(done.stdout)
    wait_until(lambda: set(kinds_recorded(dep.recordings, run)) >= RECORDED, 20,
               what=f"the recording of run {run} on the cell host")
    kinds = kinds_recorded(dep.recordings, run)
    assert kinds["upload"] == 1 and kinds["execute"] == 1 and kinds["report"] == 1, kinds
    return run


def test_plan_upload_execute_and_record_across_four_hosts(deployment):
    dep = deployment
    _submit_and_check(dep, "first")
    status = dep.deltaplan("status", "--json", *(a for s in SERVICES for a in ("--service", s)))
    assert status.returncode == 0, status.stderr
    obj = json.loads(status.stdout)
    hosts = {s["service"]: s["host"] for s in obj["services"] if s.get("answered")}
    assert hosts == {**dict.fromkeys(PLANNING, "planning"), **dict.fromkeys(CELL, "cell")}, hosts
    assert [p["connected"] for p in obj["plc"]] == [True], obj["plc"]


def test_a_link_cut_mid_run_ends_it_named_and_the_next_run_succeeds(deployment):
    dep = deployment
    out = dep.out("cut")
    proc = dep.net.run("operator", [PY, "-m", "deltaplan", "submit", LONG, "--out", str(out),
                                    "--upload", "--execute", "--timeout", "2"],
                       env=dep.env("operator"), name="submit (cut)")
    proc.wait_line(r"^execute\s+\[", timeout=60, stream="stderr")     # the robot moves
    t_cut = time.monotonic()
    dep.net.cut("planning")
    dep.net.cut("cell")
    code = proc.wait(timeout=30)
    time.sleep(max(0.0, t_cut + CUT_S - time.monotonic()))
    t_back = time.monotonic()
    dep.net.restore("planning")
    dep.net.restore("cell")
    # the operator's run ended with a named outcome, not a hang nor a traceback
    err = "\n".join(proc.stderr)
    assert code == 4, err
    assert re.search(r"^error: the plc_gateway did not answer the execution of run \S+ within 2 s",
                     err, re.M), err
    assert "Traceback" not in err
    # usable again: every service answers a query through its own session (a new one, when
    # the router dropped the old one: the lease ran out while the link was cut)
    usable = dep.wait_usable(t_back) - t_back
    dropped = sorted(dep.changes(t_cut, "down"))
    assert usable <= USABLE_WITHIN_S, f"{dep.transport}: usable again only after {usable:.2f} s"
    # the PLC went on under the gateway on its own host: it finished the motion (Done), or its
    # watchdog stopped it (Fault), never left moving
    status = dep.deltaplan("status", "--json", "--service", "plc_gateway")
    assert status.returncode == 0, status.stderr
    plc = json.loads(status.stdout)["plc"]
    assert [p["connected"] for p in plc] == [True], plc
    assert plc[0]["state"] in ("Done", "Idle", "Fault"), plc
    print(f"\n{dep.transport}: links cut {CUT_S:g} s; sessions the router dropped: "
          f"{', '.join(dropped) or 'none'}; every service usable again {usable:.2f} s after the "
          f"links returned; the PLC {plc[0]['state']}")
    # and the next run goes through, recorded
    _submit_and_check(dep, "after-cut")
