"""compose.yaml, validated offline: against the compose-spec JSON schema (vendored in
tests/data/compose-spec.json) and by running each service's command with --help."""
import importlib.util
import json
import re
import subprocess

import jsonschema
import pytest
import yaml

from tests.conftest import PY, REPO, child_env

COMPOSE = REPO / "compose.yaml"
SCHEMA = REPO / "tests" / "data" / "compose-spec.json"
DELTAPLAN_SERVICES = ["segmenter", "timescaler", "kinematics", "recorder", "plc_gateway",
                      "console", "plc_sim"]


def _compose():
    return yaml.safe_load(COMPOSE.read_text())


def test_compose_file_is_valid_against_the_compose_spec():
    schema = json.loads(SCHEMA.read_text())
    validator = jsonschema.Draft201909Validator(schema)
    errors = sorted(validator.iter_errors(_compose()), key=lambda e: list(e.path))
    assert not errors, "\n".join(f"{list(e.path)}: {e.message}" for e in errors)


def test_schema_catches_mistakes():
    bad = _compose()
    bad["services"]["recorder"]["restart_policy"] = "always"     # not a compose key
    bad["services"]["router"]["ports"] = "7447:7447"              # must be a list
    validator = jsonschema.Draft201909Validator(json.loads(SCHEMA.read_text()))
    assert len(list(validator.iter_errors(bad))) >= 2


def test_services_images_volumes_and_environment():
    c = _compose()
    services = c["services"]
    assert services["router"]["image"].startswith("eclipse/zenohd")
    assert set(DELTAPLAN_SERVICES) <= set(services)
    images = {services[n]["image"] for n in DELTAPLAN_SERVICES}
    assert images == {"deltaplan:latest"}                          # one image for all
    assert [n for n in DELTAPLAN_SERVICES if "build" in services[n]] == ["segmenter"]
    assert "recordings" in c["volumes"]
    assert "recordings:/recordings" in services["recorder"]["volumes"]
    assert services["plc_sim"]["profiles"] == ["sim"]
    for n in DELTAPLAN_SERVICES:
        if n != "plc_sim":
            assert services[n]["environment"]["DELTAPLAN_ENDPOINT"].startswith(
                "${DELTAPLAN_ENDPOINT:-tcp/router:7447}")
            assert services[n]["depends_on"] == ["router"]
    assert "DELTAPLAN_PLC_ENDPOINT" in services["plc_gateway"]["environment"]
    # the console listens off loopback in its container: it must get its users file
    console = services["console"]
    assert console["secrets"] == ["console_users"]
    assert c["secrets"]["console_users"]["file"] == "./certs/console-users"
    cmd = console["command"]
    assert cmd[cmd.index("--password-file") + 1] == "/run/secrets/console_users"
    dockerfile = (REPO / "Dockerfile").read_text()
    assert re.search(r"^FROM python:3\.11-slim", dockerfile, re.M) and "pip install" in dockerfile


@pytest.mark.parametrize("name", DELTAPLAN_SERVICES)
def test_each_service_command_is_a_real_entry_point(name):
    command = _compose()["services"][name]["command"]
    assert command[:2] == ["python", "-m"], command
    module = command[2]
    assert module == f"services.{name}"
    if importlib.util.find_spec(f"{module}.__main__") is None:
        pytest.skip(f"{module} has no __main__ yet (being written)")
    proc = subprocess.run([PY, "-m", module, "--help"], cwd=REPO, env=child_env(),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "usage:" in proc.stdout
    # Every option the compose command passes is one the entry point knows.
    for opt in (a for a in command[3:] if a.startswith("--")):
        assert opt in proc.stdout, f"{module} --help does not list {opt}"
