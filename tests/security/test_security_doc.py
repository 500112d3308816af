"""The compose override of docs/security.md (TLS in the testbed) is valid compose on top of
compose.yaml and gives every service its identity, a tls/ endpoint and only its own key."""
import json
import re

import jsonschema
import yaml

from shared.certs import ZENOH_IDENTITIES

from tests.conftest import REPO

DOC = REPO / "docs" / "security.md"
MARKER = "<!-- compose.tls.yaml"


def _override() -> dict:
    text = DOC.read_text()
    after = text[text.index(MARKER):]
    m = re.search(r"```yaml\n(.*?)```", after, re.S)
    assert m, "no yaml block after the marker"
    return yaml.safe_load(m.group(1))


REPLACED = ("command", "entrypoint", "image")


def _merge(base, over, key: str = ""):
    """Compose's merge, enough for this file: mappings merge, command / entrypoint replace,
    other lists (volumes, ports) append."""
    if isinstance(base, dict) and isinstance(over, dict):
        out = dict(base)
        for k, v in over.items():
            out[k] = _merge(base[k], v, k) if k in base else v
        return out
    if isinstance(base, list) and isinstance(over, list) and key not in REPLACED:
        return base + [v for v in over if v not in base]
    return over


def test_the_override_is_valid_compose_and_every_service_has_its_identity():
    base = yaml.safe_load((REPO / "compose.yaml").read_text())
    over = _override()
    merged = _merge(base, {k: v for k, v in over.items() if not k.startswith("x-")})
    schema = json.loads((REPO / "tests" / "data" / "compose-spec.json").read_text())
    errors = list(jsonschema.Draft201909Validator(schema).iter_errors(merged))
    assert not errors, [f"{list(e.path)}: {e.message}" for e in errors]
    services = merged["services"]
    router = services["router"]
    assert router["command"][:4] == ["python", "-m", "shared.bus", "router"]
    assert "tls/0.0.0.0:7447" in router["command"]
    assert router["environment"]["DELTAPLAN_TLS_DIR"] == "/certs/zenoh"
    zenoh_clients = [n for n in services if n not in ("router", "plc_sim")]
    assert set(zenoh_clients) == {"segmenter", "timescaler", "kinematics", "recorder",
                                  "plc_gateway", "console"}
    for name in ["router", *zenoh_clients]:
        svc = services[name]
        env = svc["environment"]
        if name != "router":
            assert env["DELTAPLAN_IDENTITY"] == name and name in ZENOH_IDENTITIES
            assert env["DELTAPLAN_ENDPOINT"] == "tls/router:7447"
            assert env["DELTAPLAN_TLS_DIR"] == "/certs/zenoh"
        mounted = {v.split(":")[0] for v in svc.get("volumes", []) if "certs/zenoh" in v}
        assert mounted == {"./certs/zenoh/ca.pem", f"./certs/zenoh/{name}.pem",
                           f"./certs/zenoh/{name}.key"}, name
        assert all(v.endswith(":ro") for v in svc["volumes"] if "certs/zenoh" in v)
    # what the gateway had before stays (its PLC settings)
    assert "DELTAPLAN_PLC_ENDPOINT" in services["plc_gateway"]["environment"]


def test_the_router_certificate_names_the_compose_service_by_default(tmp_path):
    from cryptography import x509

    from shared.certs import load_certificate, write_zenoh_set
    write_zenoh_set(tmp_path, ["operator"])
    san = load_certificate(tmp_path / "router.pem").extensions.get_extension_for_class(
        x509.SubjectAlternativeName).value
    assert "router" in san.get_values_for_type(x509.DNSName)
