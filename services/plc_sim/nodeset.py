"""The PLC interface as an OPC UA NodeSet2 XML file, exported from the simulated PLC's own
address space (:meth:`services.plc_sim.server.PlcSimServer.build_address_space`), for OPC UA
modelling tools and servers that read NodeSet2 (tested: node-opcua loads it, and it is valid
against the OPC Foundation's UANodeSet.xsd).

What the file holds: the namespace ``urn:deltaplan:plc`` (a ``<Models>`` entry with the
interface version), the ``DeltaRobot`` object under ``Objects``, each variable with its data
type, value rank, array dimensions, access level and description, and its value at power-up of
the simulated PLC for ``robot`` (a real PLC publishes its own); each method with its
``InputArguments`` / ``OutputArguments`` properties (name, data type, value rank, description
of every argument).  No ``LastModified`` or other date, so the same interface gives the same
bytes (docs/deltaplan.NodeSet2.xml is checked to be current by
tests/services/plc_sim/test_nodeset.py).
"""
from __future__ import annotations

import xml.etree.ElementTree as Et
from typing import TYPE_CHECKING, Any, cast

from asyncua import Node, Server, ua
from asyncua.common.xmlexporter import XmlExporter, indent

from shared.plc_interface import INTERFACE_VERSION, NAMESPACE_URI, OBJECT_NAME

from services.plc_sim.model import PlcParams
from services.plc_sim.server import PlcSimServer, SimConfig

if TYPE_CHECKING:
    from shared.config import RobotConfig

#: The OPC UA base model the file requires (the namespace 0 the nodes reference).
UA_MODEL_URI = "http://opcfoundation.org/UA/"
UA_MODEL_VERSION = "1.04"


class _Exporter(XmlExporter):
    """asyncua's exporter with three corrections for other tools:

    - every variable's value and its access level (asyncua leaves values out unless all of
      them are asked for, and then warns);
    - an ExtensionObject's ``TypeId`` is the node id of its *Default XML* encoding (i=297 for
      Argument), as OPC 10000-6 5.3.1.16 wants; asyncua writes the data type's (i=296), which
      node-opcua reads as an unknown type and loads the method arguments empty;
    - a ``<Models>`` entry naming the interface's namespace and version.
    """

    def __init__(self, server: Server) -> None:
        super().__init__(server)
        self._encodings: dict[ua.NodeId, str] = {}
        self.root = cast(Et.Element, self.etree.getroot())

    async def add_etree_variable(self, node: Node) -> None:
        el = await self._add_node_common("UAVariable", node)
        await self.add_variable_common(node, el, True)
        variant = (await node.read_attribute(ua.AttributeIds.AccessLevel)).Value
        access = variant.Value if variant is not None else 0
        if access not in (0, ua.AccessLevel.CurrentRead.mask):
            el.attrib["AccessLevel"] = str(access)

    async def _extobj_to_etree(self, val_el: Et.Element, name: str, dtype: ua.NodeId, val: Any) -> None:
        await super()._extobj_to_etree(val_el, name, dtype, val)
        type_id = val_el[-1][0][0]      # ExtensionObject / TypeId / Identifier
        type_id.text = await self._xml_encoding(dtype)

    async def _xml_encoding(self, dtype: ua.NodeId) -> str:
        if dtype not in self._encodings:
            node = self.server.get_node(dtype)
            for enc in await node.get_referenced_nodes(ua.ObjectIds.HasEncoding, ua.BrowseDirection.Forward):
                if (await enc.read_browse_name()).Name == "Default XML":
                    self._encodings[dtype] = self._node_to_string(enc.nodeid)
                    break
            else:
                raise ValueError(f"data type {dtype.to_string()} has no Default XML encoding")
        return self._encodings[dtype]

    def add_models(self) -> None:
        models = Et.Element("Models")
        model = Et.SubElement(models, "Model", {"ModelUri": NAMESPACE_URI, "Version": INTERFACE_VERSION})
        Et.SubElement(model, "RequiredModel", {"ModelUri": UA_MODEL_URI, "Version": UA_MODEL_VERSION})
        self.root.insert(1, models)      # after NamespaceUris, before Aliases (the XSD's order)


async def _interface_nodes(server: Server) -> list[Node]:
    """The DeltaRobot object and everything below it in the interface's namespace, depth first
    in the order the simulated PLC created them."""
    idx = await server.get_namespace_index(NAMESPACE_URI)
    root = server.get_node(ua.NodeId(OBJECT_NAME, idx))  # type: ignore[arg-type]  # asyncua annotates its own int/str subclasses
    nodes = [root]

    async def walk(node: Node) -> None:
        for child in await node.get_children():
            if child.nodeid.NamespaceIndex == idx:
                nodes.append(child)
                await walk(child)
    await walk(root)
    return nodes


async def export_nodeset(robot: RobotConfig) -> bytes:
    """The interface as NodeSet2 XML (UTF-8 bytes, with an XML declaration), from the address
    space the simulated PLC builds for ``robot`` (not started: no port is opened)."""
    sim = PlcSimServer(SimConfig(params=PlcParams.from_robot(robot)))
    server = Server()
    await server.init()
    await sim.build_address_space(server)
    exporter = _Exporter(server)
    await exporter.build_etree(await _interface_nodes(server))
    exporter.add_models()
    indent(exporter.root)
    return Et.tostring(exporter.root, encoding="utf-8", xml_declaration=True)  # indent() ends it with a newline
