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
            env = services[n]["environment"]
            assert env["DELTAPLAN_ENDPOINT"] == "${DELTAPLAN_ENDPOINT:-tls/router:7447}"
            assert env["DELTAPLAN_IDENTITY"] == n and env["DELTAPLAN_TLS_DIR"] == "/certs/zenoh"
            assert services[n]["depends_on"]["router"] == {"condition": "service_started"}
            zenoh = {v for v in services[n]["volumes"] if "certs/zenoh" in v}
            assert zenoh == {f"./certs/zenoh/{f}:/certs/zenoh/{f}:ro"     # its own key only
                             for f in ("ca.pem", f"{n}.pem", f"{n}.key")}, n
    assert "DELTAPLAN_PLC_ENDPOINT" in services["plc_gateway"]["environment"]
    # OPC UA: the gateway and the simulator get their own key and the other's certificate
    assert {v.split(":")[0] for v in services["plc_gateway"]["volumes"] if ".der" in v or
            v.endswith(".key:ro") and "zenoh" not in v} == {
        "./certs/gateway.der", "./certs/gateway.key", "./certs/server.der"}
    assert {v.split(":")[0] for v in services["plc_sim"]["volumes"]} == {
        "./certs/server.der", "./certs/server.key", "./certs/gateway.der"}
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


# ---------------------------------------------------------------- health and start order

def test_every_deltaplan_service_has_a_healthcheck_from_its_liveliness():
    """Each bus service's healthcheck is ``deltaplan status --service <itself>`` and parses as
    such with the real command line; the simulator (not on the bus) checks its OPC UA port."""
    from deltaplan.cli import build_parser
    services = _compose()["services"]
    for name in DELTAPLAN_SERVICES:
        check = services[name]["healthcheck"]
        assert {"interval", "timeout", "retries", "start_period"} <= set(check), name
        test = check["test"]
        assert test[0] == "CMD", name
        if name == "plc_sim":
            assert test[1:3] == ["python", "-c"] and "4840" in test[3]
            assert "opc.tcp://0.0.0.0:4840" in services[name]["command"]
            continue
        assert test[1:3] == ["deltaplan", "status"], name
        args = build_parser("status").parse_args(test[2:])
        assert args.service == [name] and args.timeout < _seconds(check["timeout"]), name


def _seconds(duration: str) -> float:
    m = re.fullmatch(r"(\d+)s", duration)
    assert m, duration
    return float(m.group(1))


def test_depends_on_waits_for_health_where_it_matters_and_has_no_cycle():
    services = _compose()["services"]
    deps = {n: (s.get("depends_on") or {}) for n, s in services.items()}
    for name, d in deps.items():
        assert isinstance(d, dict) or d == [], name           # conditions, or nothing
        for target, cond in (d.items() if isinstance(d, dict) else []):
            assert target in services and "profiles" not in services[target], (name, target)
            assert cond["condition"] in ("service_started", "service_healthy"), (name, target)
            if cond["condition"] == "service_healthy":
                assert "healthcheck" in services[target], (name, target)
    healthy = {n: {t for t, c in d.items() if c["condition"] == "service_healthy"}
               for n, d in deps.items() if isinstance(d, dict)}
    for stage in ("segmenter", "timescaler", "kinematics", "plc_gateway"):
        assert healthy[stage] == {"recorder"}            # every run recorded from its start
    assert healthy["console"] == {"segmenter", "timescaler", "kinematics", "plc_gateway"}
    assert deps["recorder"] == {"router": {"condition": "service_started"}}
    # no cycle: a topological order exists
    left = {n: set(d) if isinstance(d, dict) else set() for n, d in deps.items()}
    while left:
        ready = [n for n, d in left.items() if not d & set(left)]
        assert ready, f"depends_on has a cycle among {sorted(left)}"
        for n in ready:
            del left[n]


# ---------------------------------------------------------------- the PLC endpoint

_VAR = re.compile(r"\$(?:\$|\{(?P<name>\w+)(?:(?P<op>:?[-?])(?P<arg>[^}]*))?\}|(?P<bare>\w+))")


class Unset(Exception):
    pass


def interpolate(value, env: dict[str, str]):
    """Compose's interpolation (compose-spec, "Interpolation"): ``${VAR}``, ``$VAR``,
    ``${VAR:-default}`` / ``${VAR-default}``, ``${VAR:?error}`` / ``${VAR?error}``, ``$$``;
    :class:`Unset` with compose's message for a required variable."""
    if isinstance(value, dict):
        return {k: interpolate(v, env) for k, v in value.items()}
    if isinstance(value, list):
        return [interpolate(v, env) for v in value]
    if not isinstance(value, str):
        return value

    def one(m: re.Match) -> str:
        if m.group(0) == "$$":
            return "$"
        name = m.group("name") or m.group("bare")
        op, arg = m.group("op"), m.group("arg") or ""
        have = env.get(name)
        empty = have is None or (have == "" and op is not None and op.startswith(":"))
        if op in (":-", "-"):
            return arg if empty else have
        if op in (":?", "?"):
            if empty:
                raise Unset(f"required variable {name} is missing a value: {arg}")
            return have
        return have or ""
    return _VAR.sub(one, value)


def test_the_plc_endpoint_is_required_and_named_when_unset():
    """Without DELTAPLAN_PLC_ENDPOINT compose stops before starting anything, naming it and
    the simulator's address; the gateway gets what is set; no other variable is required."""
    raw = _compose()
    with pytest.raises(Unset) as info:
        interpolate(raw, {})
    assert str(info.value) == ("required variable DELTAPLAN_PLC_ENDPOINT is missing a value: "
                               "set the PLC's opc.tcp:// endpoint (opc.tcp://plc_sim:4840 with "
                               "--profile sim)")
    with pytest.raises(Unset):
        interpolate(raw, {"DELTAPLAN_PLC_ENDPOINT": ""})
    c = interpolate(raw, {"DELTAPLAN_PLC_ENDPOINT": "opc.tcp://plc_sim:4840"})
    env = c["services"]["plc_gateway"]["environment"]
    assert env["DELTAPLAN_PLC_ENDPOINT"] == "opc.tcp://plc_sim:4840"
    assert env["DELTAPLAN_ENDPOINT"] == "tls/router:7447"
    assert c["services"]["router"]["image"] == "eclipse/zenohd:1.10.2"
    # the address the message gives is the simulator's: its service name and port
    assert "plc_sim" in c["services"] and "4840" in c["services"]["plc_sim"]["expose"]
    schema = json.loads(SCHEMA.read_text())
    assert not list(jsonschema.Draft201909Validator(schema).iter_errors(c))


def test_interpolation_follows_the_spec():
    assert interpolate("${A:-x}/${B-y}/$C/$$D/${E}", {"B": "", "C": "c"}) == "x//c/$D/"
    assert interpolate("${A?must}", {"A": ""}) == ""
    with pytest.raises(Unset, match="required variable A is missing a value: must"):
        interpolate("${A?must}", {})


# ---------------------------------------------------------------- the router's config file

ZENOHD = REPO / "deploy" / "zenohd.json5"


def test_zenohd_config_is_the_generated_one_with_tls_and_the_access_policy():
    import zenoh

    from shared.bus.policy import access_policy
    text = ZENOHD.read_text()
    made = re.search(r"^//\s+python -m shared\.bus (zenohd-config .*)$", text, re.M)
    assert made, "the file does not say how it was made"
    proc = subprocess.run([PY, "-m", "shared.bus", *made.group(1).split()], cwd=REPO,
                          env=child_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == text, "deploy/zenohd.json5 is not what its command prints: run it again"
    conf = zenoh.Config.from_file(str(ZENOHD))                  # Zenoh itself parses it
    get = lambda path: json.loads(conf.get_json(path))          # noqa: E731
    assert get("mode") == "router" and get("scouting/multicast/enabled") is False
    assert get("listen/endpoints") == ["tls/0.0.0.0:7447"]
    tls = get("transport/link/tls")
    assert tls["enable_mtls"] is True and tls["verify_name_on_connect"] is True
    acl = get("access_control")
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert _no_none(acl) == access_policy()     # Zenoh fills in the fields not given as null
    # compose mounts the file where the command reads it, and the very files it names
    router = _compose()["services"]["router"]
    assert router["command"] == ["-c", "/etc/zenohd/zenohd.json5"]
    mounts = {v.split(":")[1]: v.split(":")[0] for v in router["volumes"]}
    assert mounts["/etc/zenohd/zenohd.json5"] == "./deploy/zenohd.json5"
    for key in ("root_ca_certificate", "listen_certificate", "listen_private_key"):
        assert tls[key] in mounts, key
        assert mounts[tls[key]] == "./certs/zenoh/" + tls[key].rsplit("/", 1)[1]


def _no_none(value):
    if isinstance(value, dict):
        return {k: _no_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_no_none(v) for v in value]
    return value


def test_a_router_from_the_zenohd_config_serves_tls_and_enforces_the_policy(tmp_path):
    """The file, with its certificate folder and port moved here, runs a router (the same
    Zenoh as zenohd 1.10.2): the operator's command reaches a subscriber, a stage's forged
    command does not, and a client without a certificate gets no session."""
    import zenoh

    from shared import bus, keys
    from shared.certs import write_zenoh_set
    from shared.errors import TransportError

    from tests.conftest import wait_until
    write_zenoh_set(tmp_path, ["operator", "segmenter"])
    port = bus.free_port()
    text = ZENOHD.read_text().replace("/certs/zenoh", str(tmp_path)).replace(
        "tls/0.0.0.0:7447", f"tls/127.0.0.1:{port}")
    endpoint = f"tls/127.0.0.1:{port}"
    router = zenoh.open(zenoh.Config.from_json5(text))
    try:
        got = []
        with bus.open_session(endpoint, identity="operator", tls_dir=tmp_path) as op, \
                bus.open_session(endpoint, identity="segmenter", tls_dir=tmp_path) as seg:
            run = keys.new_run_id()
            key, own = (keys.run_key("rl5-1450", run, k) for k in ("execute", "segments"))
            sub = bus.subscribe_raw(op, keys.run_prefix("rl5-1450", run),
                                    lambda k, p, t: got.append((str(k).rsplit("/", 1)[1], bytes(p))))
            for s, k in ((seg, key), (seg, own), (op, key)):
                assert bus.wait_matching(s, k, 10)
            seg.put(key, b"forged")                     # a stage may not command the gateway,
            seg.put(own, b"segments")                   # ... but may put its outputs: after
            op.put(key, b"operator")                    # the forged one on the same link
            wait_until(lambda: len(got) >= 2, what="the stage's output and the command")
            assert sorted(got) == [("execute", b"operator"), ("segments", b"segments")]
            sub.undeclare()
        with pytest.raises(TransportError):
            with bus.open_session(f"tcp/127.0.0.1:{port}"):
                pass
    finally:
        router.close()


# ---------------------------------------------------------------- documented commands

DOC = REPO / "docs" / "deployment.md"


def _shell_commands(text: str) -> list[list[str]]:
    """The commands of shell text: comments dropped, ``\\`` continuations joined, split at
    ``&``, ``&&``, ``;``, ``|``, leading ``VAR=value`` assignments and ``export`` lines dropped."""
    import shlex
    out = []
    for line in text.replace("\\\n", " ").splitlines():
        lexer = shlex.shlex(line, posix=True, punctuation_chars="&;|")
        lexer.whitespace_split = True
        lexer.commenters = "#"
        words: list[str] = []
        for tok in [*lexer, ";"]:
            if tok and set(tok) <= set("&;|"):
                while words and re.fullmatch(r"[A-Z_][A-Z0-9_]*=.*", words[0]):
                    words.pop(0)
                if words and words[0] not in ("export", ">"):
                    out.append(words)
                words = []
            else:
                words.append(tok)
    return out


def documented_commands() -> list[list[str]]:
    """The commands of docs/deployment.md's code blocks and of compose.yaml's header comment
    (a usage synopsis, with ``[...]``, is not a command)."""
    doc = DOC.read_text()
    blocks = re.findall(r"^```[a-z]*\n(.*?)^```", doc, re.S | re.M)
    header = "\n".join(l[1:] for l in COMPOSE.read_text().splitlines()
                       if re.match(r"#\s{3,}(deltaplan|docker|python|[A-Z_]+=\S+) ", l))
    cmds = [c for text in [*blocks, header] for c in _shell_commands(text)]
    return [[w for w in c if not w.startswith(">")] for c in cmds
            if not any(w.startswith("[") for w in c)]


def check_command(argv: list[str], helps: dict) -> str | None:
    """Why ``argv`` would fail, or None: ``deltaplan ...`` by the real parser; ``python -m M``
    by M's ``--help`` listing every option given; ``docker compose up`` by the services named
    existing; any other program is not ours (None)."""
    import contextlib
    import io

    from deltaplan.cli import build_parser, chosen_command
    if argv[0] == "deltaplan":
        err = io.StringIO()
        try:
            with contextlib.redirect_stderr(err):
                build_parser(chosen_command(argv[1:])).parse_args(argv[1:])
        except SystemExit as exc:
            return f"{' '.join(argv)}: exit {exc.code}: {err.getvalue().strip().splitlines()[-1:]}"
        return None
    if argv[:2] == ["python", "-m"]:
        module, rest = argv[2], argv[3:]
        sub = [rest[0]] if module == "shared.bus" and rest else []
        key = (module, *sub)
        if key not in helps:
            helps[key] = subprocess.run([PY, "-m", module, *sub, "--help"], cwd=REPO,
                                        env=child_env(), capture_output=True, text=True,
                                        timeout=60)
        proc = helps[key]
        if proc.returncode != 0:
            return f"{' '.join(argv)}: --help exits {proc.returncode}: {proc.stderr[-200:]}"
        bad = [o.split("=")[0] for o in rest if o.startswith("--")
               and not re.search(rf"{re.escape(o.split('=')[0])}\b", proc.stdout)]
        return f"{' '.join(argv)}: {module} knows no {bad}" if bad else None
    if argv[:3] == ["docker", "compose", "up"] or argv[:4] == ["docker", "compose", "--profile", "sim"]:
        names = [w for w in argv[2:] if not w.startswith("-") and w not in ("up", "sim")]
        unknown = [n for n in names if n not in _compose()["services"]]
        return f"{' '.join(argv)}: no service {unknown}" if unknown else None
    return None


def test_every_documented_command_parses():
    cmds = documented_commands()
    # what the page and compose.yaml must keep giving (so the extraction cannot go blind)
    flat = [" ".join(c) for c in cmds]
    for want in ("deltaplan certs --zenoh --out certs/zenoh", "deltaplan certs --out certs",
                 "deltaplan status --service segmenter", "deltaplan status --json",
                 "python -m shared.bus router --listen tls/10.0.0.5:7447",
                 "python -m services.plc_gateway --plc opc.tcp://192.168.0.10:4840",
                 "docker compose up -d --no-deps segmenter timescaler kinematics"):
        assert any(f.startswith(want) for f in flat), want
    helps: dict = {}
    problems = [p for p in (check_command(c, helps) for c in cmds) if p]
    assert not problems, "\n".join(problems)


def test_the_command_check_catches_what_the_issue_found():
    helps: dict = {}
    assert "unrecognized arguments: certs" in check_command(["deltaplan", "certs", "certs"], helps)
    assert "knows no ['--no-such']" in check_command(
        ["python", "-m", "services.recorder", "--no-such", "x"], helps)
    assert check_command(["docker", "compose", "up", "--no-deps", "nosuch"], helps)
    assert check_command(["deltaplan", "status", "--service", "x", "--json"], helps) is None
    assert _shell_commands("A=1 B=2 deltaplan x --y \\\n  z & python -m m  # c\nexport Q=1\n") == [
        ["deltaplan", "x", "--y", "z"], ["python", "-m", "m"]]
