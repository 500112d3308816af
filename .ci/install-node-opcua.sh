#!/usr/bin/env bash
# Installs node-opcua, the independent OPC UA server (Node.js) that the NodeSet2 test loads
# docs/deltaplan.NodeSet2.xml into (tests/services/plc_sim/test_nodeset_node_opcua.py), into
# .ci/node-opcua/node_modules at the versions of .ci/node-opcua/package-lock.json; Debian's
# nodejs and npm when node is missing.  Idempotent and quick when it is there already.
set -euo pipefail
cd "$(dirname "$0")/node-opcua"
SUDO=""
if [ "$(id -u)" != 0 ] && command -v sudo >/dev/null; then SUDO="sudo"; fi

if ! command -v node >/dev/null || ! command -v npm >/dev/null; then
    export DEBIAN_FRONTEND=noninteractive
    $SUDO apt-get update -q
    $SUDO apt-get install -y -q --no-install-recommends nodejs npm
fi
if ! [ -f node_modules/.package-lock.json ] || ! cmp -s package-lock.json .installed-lock.json; then
    npm ci --no-audit --no-fund --loglevel=error
    cp package-lock.json .installed-lock.json
fi
echo "node-opcua: $(node -p 'require("./node_modules/node-opcua-server/package.json").version') on node $(node --version)"
