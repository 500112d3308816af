"""The PLC interface as NodeSet2 XML (services/plc_sim/nodeset.py, ``deltaplan plc-nodeset``):
the shipped docs/deltaplan.NodeSet2.xml is what the simulated PLC exports today, it is valid
against the OPC Foundation's UANodeSet.xsd, and an independent OPC UA server (node-opcua,
Node.js: not asyncua) that loads it serves the interface of shared/plc_interface.py, checked
from a client by browsing and by ``deltaplan plc-check``'s address-space clauses.

node-opcua and the XSD (shipped in node-opcua-nodesets) come from .ci/install-node-opcua.sh,
which ``make test`` runs; without them these tests skip, except under CI, where they fail."""
from __future__ import annotations

import asyncio
import json
import os
import shutil
import xml.etree.ElementTree as Et

import pytest
from asyncua import Client, ua

from shared.plc_interface import (
    INTERFACE_VERSION,
    METHODS,
    NAMESPACE_URI,
    OBJECT_NAME,
    VARIABLES,
    WRITABLE_VARIABLES,
)

from deltaplan.cli import main as cli
from tests.conftest import REPO, Spawner, child_env

SHIPPED = REPO / "docs" / "deltaplan.NodeSet2.xml"
NODE_MODULES = REPO / ".ci" / "node-opcua" / "node_modules"
XSD = NODE_MODULES / "node-opcua-nodesets" / "nodesets" / "UANodeSet.xsd"
SERVER_JS = REPO / "tests" / "services" / "plc_sim" / "node_opcua_server.js"
#: NodeIds of the built-in data types in namespace 0 (OPC 10000-6 5.1.2, by hand)
BUILTIN_IDS = {"Boolean": 1, "Int32": 6, "UInt32": 7, "Double": 11, "String": 12}
ARGUMENT_TYPE_ID = 296      # the Argument structure (OPC 10000-3 8.6)
NS = {"n": "http://opcfoundation.org/UA/2011/03/UANodeSet.xsd"}


def _need(what: str, present: bool) -> None:
    if present:
        return
    message = f"{what} missing: run .ci/install-node-opcua.sh (make test does)"
    if os.environ.get("CI"):
        pytest.fail(message)
    pytest.skip(message)


def test_the_shipped_nodeset_is_what_the_simulator_exports(tmp_path, capsys):
    out = tmp_path / "deltaplan.NodeSet2.xml"
    assert cli(["plc-nodeset", "-o", str(out)]) == 0
    assert "wrote" in capsys.readouterr().err
    assert out.read_bytes() == SHIPPED.read_bytes(), \
        "docs/deltaplan.NodeSet2.xml is stale: deltaplan plc-nodeset -o docs/deltaplan.NodeSet2.xml"


def test_plc_nodeset_names_a_directory_it_cannot_write_to(tmp_path, capsys):
    assert cli(["plc-nodeset", "-o", str(tmp_path / "absent" / "x.xml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"error: {tmp_path / 'absent'}: directory does not exist"


def test_the_nodeset_declares_every_variable_and_method_with_its_type():
    """Read as plain XML (no OPC UA library): each element of shared/plc_interface.py with its
    data type, value rank, access level and, for methods, its argument names."""
    root = Et.parse(SHIPPED).getroot()
    assert [u.text for u in root.findall("n:NamespaceUris/n:Uri", NS)] == [NAMESPACE_URI]
    model = root.find("n:Models/n:Model", NS)
    assert model is not None and model.get("ModelUri") == NAMESPACE_URI
    assert model.get("Version") == INTERFACE_VERSION
    aliases = {a.get("Alias"): a.text for a in root.findall("n:Aliases/n:Alias", NS)}
    nodes = {n.get("NodeId"): n for n in root}
    obj = nodes[f"ns=1;s={OBJECT_NAME}"]
    assert obj.tag.endswith("UAObject") and obj.get("ParentNodeId") == "i=85"      # Objects
    for name, (typ, rank, desc) in VARIABLES.items():
        var = nodes[f"ns=1;s={OBJECT_NAME}.{name}"]
        assert var.tag.endswith("UAVariable") and var.get("BrowseName") == f"1:{name}"
        assert aliases[var.get("DataType")] == f"i={BUILTIN_IDS[typ]}", name
        assert int(var.get("ValueRank", "-1")) == rank, name
        assert var.findtext("n:Description", namespaces=NS) == desc
        assert int(var.get("AccessLevel", "1")) == (3 if name in WRITABLE_VARIABLES else 1), name
    for name, (inputs, outputs) in METHODS.items():
        method = nodes[f"ns=1;s={OBJECT_NAME}.{name}"]
        assert method.tag.endswith("UAMethod")
        props = {nodes[r.text].get("BrowseName"): nodes[r.text]
                 for r in method.findall("n:References/n:Reference", NS)
                 if r.get("ReferenceType") == "HasProperty"}
        for key, args in (("0:InputArguments", inputs), ("0:OutputArguments", outputs)):
            if not args:
                assert key not in props, name
                continue
            names = [e.text for e in props[key].iter() if e.tag.endswith("}Name")]
            assert names == [a[0] for a in args], (name, key)


def test_the_nodeset_is_valid_against_the_ua_nodeset_xsd():
    _need("UANodeSet.xsd (node-opcua-nodesets)", XSD.is_file())
    from lxml import etree
    schema = etree.XMLSchema(etree.parse(str(XSD)))
    doc = etree.parse(str(SHIPPED))
    assert schema.validate(doc), "\n".join(str(e) for e in schema.error_log)


@pytest.fixture(scope="module")
def node_opcua(tmp_path_factory):
    """node-opcua serving the shipped NodeSet on a free loopback port: its endpoint URL."""
    from shared.bus.process import free_port
    _need("node", shutil.which("node") is not None)
    _need("node-opcua", (NODE_MODULES / "node-opcua-server").is_dir())
    spawner = Spawner()
    pki = tmp_path_factory.mktemp("node-opcua-pki")
    env = child_env(NODE_PATH=str(NODE_MODULES))
    try:
        port = free_port()
        proc = spawner(["node", str(SERVER_JS), str(SHIPPED), str(port), str(pki)], env=env,
                       name="node-opcua")
        proc.wait_line(r"^ready opc\.tcp://", timeout=30, stream="stdout")
        yield f"opc.tcp://127.0.0.1:{port}"
    finally:
        spawner.close()


async def _browse(url: str) -> tuple[dict, dict]:
    """What a client sees under DeltaRobot: {variable: (DataType id, ValueRank, AccessLevel)},
    {method: {"InputArguments" / "OutputArguments": [(name, DataType id, ValueRank, text)]}}."""
    async with Client(url) as c:
        idx = (await c.get_namespace_array()).index(NAMESPACE_URI)
        obj = c.get_node(ua.NodeId(OBJECT_NAME, idx))  # type: ignore[arg-type]
        variables, methods = {}, {}
        for child in await obj.get_children():
            name = (await child.read_browse_name()).Name
            assert child.nodeid == ua.NodeId(f"{OBJECT_NAME}.{name}", idx), name  # type: ignore[arg-type]
            if await child.read_node_class() == ua.NodeClass.Variable:
                dtype = await child.read_data_type()
                access = (await child.read_attribute(ua.AttributeIds.AccessLevel)).Value.Value
                variables[name] = (dtype.NamespaceIndex, dtype.Identifier, await child.read_value_rank(), access)
                continue
            assert await child.read_node_class() == ua.NodeClass.Method, name
            methods[name] = {}
            for prop in await child.get_properties():
                assert await prop.read_data_type() == ua.NodeId(ARGUMENT_TYPE_ID)
                methods[name][(await prop.read_browse_name()).Name] = [
                    (a.Name, a.DataType.Identifier, a.ValueRank, a.Description.Text)
                    for a in await prop.read_value()]
        return variables, methods


def test_node_opcua_loads_the_nodeset_and_serves_the_interface(node_opcua):
    variables, methods = asyncio.run(_browse(node_opcua))
    assert variables == {name: (0, BUILTIN_IDS[typ], rank, 3 if name in WRITABLE_VARIABLES else 1)
                         for name, (typ, rank, _) in VARIABLES.items()}
    want = {}
    for name, (inputs, outputs) in METHODS.items():
        want[name] = {key: [(n, BUILTIN_IDS[t], r, d) for n, t, r, d in args]
                      for key, args in (("InputArguments", inputs), ("OutputArguments", outputs)) if args}
    assert methods == want


def test_plc_check_address_space_clauses_pass_against_node_opcua(node_opcua, capsys):
    """The gateway's own conformance clauses for the address space find the interface in the
    independent server (the state-machine clauses need a PLC behind the nodes)."""
    code = cli(["plc-check", node_opcua, "--insecure", "--json", "--only", "address-space",
                "--only", "types", "--only", "interface-version"])
    results = json.loads(capsys.readouterr().out)
    assert [(r["clause"], r["verdict"]) for r in results] == [
        ("address-space", "pass"), ("types", "pass"), ("interface-version", "pass")]
    assert code == 0
