// An independent OPC UA server (node-opcua, Node.js) serving a NodeSet2 XML file, for
// tests/services/plc_sim/test_nodeset_node_opcua.py.
//   node node_opcua_server.js NODESET.xml PORT PKI_DIR
// Loads the standard namespace 0 and NODESET.xml, listens on opc.tcp://127.0.0.1:PORT without
// security (anonymous), prints "ready <endpoint>" once it serves, stops on SIGTERM / SIGINT.
// Needs .ci/install-node-opcua.sh (NODE_PATH=.ci/node-opcua/node_modules).
"use strict";
const { OPCUAServer } = require("node-opcua-server");
const { OPCUACertificateManager } = require("node-opcua-certificate-manager");
const { MessageSecurityMode, SecurityPolicy } = require("node-opcua-secure-channel");
const { nodesets } = require("node-opcua-nodesets");

async function main() {
  const [nodeset, port, pki] = process.argv.slice(2);
  const server = new OPCUAServer({
    port: Number(port),
    hostname: "127.0.0.1",
    nodeset_filename: [nodesets.standard, nodeset],
    securityModes: [MessageSecurityMode.None],
    securityPolicies: [SecurityPolicy.None],
    allowAnonymous: true,
    serverCertificateManager: new OPCUACertificateManager({ rootFolder: pki, automaticallyAcceptUnknownCertificate: true }),
  });
  await server.initialize();
  await server.start();
  console.log(`ready ${server.getEndpointUrl()}`);
  const stop = async () => { await server.shutdown(0); process.exit(0); };
  process.on("SIGTERM", stop);
  process.on("SIGINT", stop);
}

main().catch((err) => { console.error(`error: ${err.message}`); process.exit(1); });
