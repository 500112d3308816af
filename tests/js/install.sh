#!/usr/bin/env bash
# Installs the test-only node packages of tests/js (package-lock.json: exact versions) into
# tests/js/node_modules; quick when they are there already.  Needs node >= 20 and npm.
set -euo pipefail
cd "$(dirname "$0")"
if [ -d node_modules/@mcap/core ] && [ node_modules/.package-lock.json -nt package-lock.json ]; then
    exit 0
fi
npm ci --no-audit --no-fund --silent
