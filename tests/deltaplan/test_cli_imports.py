"""Start-up: each process imports what it uses and nothing heavy besides (issue 12).

``deltaplan --help`` imports no command module, ``deltaplan CMD`` only CMD's; matplotlib,
scipy, Zenoh, OPC UA (asyncua) and MCAP are loaded only where they are used.  Each check runs
in a fresh interpreter and reads its ``sys.modules``: no times are measured here (the times
are bench.startup's)."""
from __future__ import annotations

import json
import os
import pkgutil
import subprocess
import sys

import pytest

from deltaplan import commands
from deltaplan.cli import COMMANDS, build_parser, chosen_command, module_name
from tests.conftest import REPO, example

HEAVY = ("numpy", "scipy", "matplotlib", "zenoh", "asyncua", "mcap", "msgpack", "cryptography")


def _loaded(code: str) -> set[str]:
    """The heavy packages loaded after ``code`` ran in a fresh interpreter."""
    probe = (f"import sys\n{code}\nimport json\n"
             f"print(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}} & set({list(HEAVY)!r}))))")
    p = subprocess.run([sys.executable, "-c", probe], cwd=str(REPO), capture_output=True, text=True,
                       timeout=120, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert p.returncode == 0, p.stderr
    return set(json.loads(p.stdout.strip().splitlines()[-1]))


def test_every_command_module_has_its_line_and_every_line_its_module():
    modules = {m.name for m in pkgutil.iter_modules(commands.__path__) if not m.name.startswith("_")}
    assert {module_name(n) for n in COMMANDS} == modules
    parser = build_parser(every=True)
    sub = next(a for a in parser._actions if a.dest == "command")
    assert {module_name(n) for n in sub.choices} == modules
    for name in COMMANDS:               # each module registered the parser named after it
        assert sub.choices[name].prog == f"deltaplan {name}"
        assert sub.choices[name].description          # its own, or its line of help


def test_the_command_is_the_first_word_that_is_not_an_option():
    assert chosen_command(["plan", "x.csv", "-o", "out"]) == "plan"
    assert chosen_command(["-h"]) is None and chosen_command([]) is None
    assert chosen_command(["nope", "plan"]) is None


def test_importing_the_cli_and_its_help_load_nothing_heavy():
    assert _loaded("import deltaplan.cli") == set()
    code = ("from deltaplan.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass")
    assert _loaded(code) == set()


@pytest.mark.parametrize("command, allowed", [
    ("plan", {"numpy"}),                     # matplotlib only with --plot
    ("fk", {"numpy"}), ("ik", {"numpy"}), ("robot", {"numpy"}),
    ("status", {"numpy", "zenoh", "msgpack"}),
    ("echo", {"numpy", "zenoh", "msgpack"}),
    ("submit", {"numpy", "zenoh", "msgpack"}),
    ("trace", {"numpy", "zenoh", "msgpack", "mcap"}),
    ("runs", {"numpy", "msgpack", "mcap"}),
    ("replay", {"numpy", "zenoh", "msgpack", "mcap"}),
    ("up", {"numpy", "zenoh", "msgpack"}),
    ("demo", {"numpy", "zenoh", "msgpack"}),
    ("compare", {"numpy", "scipy"}),
    ("certs", {"cryptography"}),
    ("plc-check", {"numpy"}),                # OPC UA only when it runs
])
def test_a_command_loads_only_what_it_uses(command, allowed):
    loaded = _loaded(f"from deltaplan.cli import build_parser\nbuild_parser({command!r})")
    assert loaded <= allowed, f"deltaplan {command} loads {sorted(loaded - allowed)}"


def test_a_plan_in_process_loads_neither_the_bus_nor_matplotlib_nor_scipy(tmp_path):
    code = ("from deltaplan.cli import main\n"
            f"assert main(['plan', {example('pick_and_place.csv')!r}, '-o', {str(tmp_path)!r}, "
            "'--v-max', '0.05', '--a-max', '0.2', '--j-max', '0.4']) == 0")
    assert _loaded(code) == {"numpy"}
    assert (tmp_path / "trajectory.csv").is_file()


def test_a_plan_in_process_does_not_import_logging(tmp_path):
    """(shared.errors.ShortenFilter is a filter object, not a logging.Filter: every command
    imports shared.errors, and logging with its imports was 21 ms of ``deltaplan plan``.)"""
    code = ("import sys\nfrom deltaplan.cli import main\n"
            f"assert main(['plan', 'examples/pick_and_place.csv', '-o', {str(tmp_path)!r}, "
            "'--v-max', '0.05', '--a-max', '0.2', '--j-max', '0.4']) == 0\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('logging', 'traceback')))")
    p = subprocess.run([sys.executable, "-c", code], cwd=str(REPO), capture_output=True, text=True,
                       timeout=120, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip().splitlines()[-1] == "[]"


@pytest.mark.parametrize("modules, allowed", [
    ("shared.bus", {"zenoh"}),                                       # the router
    ("shared.service services.segmenter.service", {"numpy", "zenoh", "msgpack"}),
    ("shared.service services.timescaler.service", {"numpy", "zenoh", "msgpack"}),
    ("shared.service services.kinematics.service", {"numpy", "zenoh", "msgpack"}),
    ("services.recorder.recorder", {"numpy", "zenoh", "msgpack", "mcap"}),
    ("services.console.server", {"numpy", "zenoh", "msgpack", "mcap"}),
    ("deltaplan.supervisor", {"zenoh"}),
    ("services.plc_sim.server", {"numpy", "asyncua", "cryptography"}),
    ("services.plc_gateway.service", {"numpy", "zenoh", "msgpack", "asyncua", "cryptography"}),
])
def test_a_service_loads_neither_matplotlib_nor_scipy_nor_opc_ua(modules, allowed):
    """(OPC UA only in the two services that speak it.)"""
    loaded = _loaded("\n".join(f"import {m}" for m in modules.split()))
    assert loaded <= allowed, f"{modules} loads {sorted(loaded - allowed)}"
