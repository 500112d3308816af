# Two commands on a fresh machine: `make demo` runs the main job (deltaplan demo), `make test` runs the tests
# (after `make lint`: ruff and mypy, configured in pyproject.toml, zero findings).
# Each creates .venv in the checkout when it is missing and installs the project into it; `make test`
# also installs Debian's chromium for the console's browser tests (.ci/install-browser.sh), node-opcua,
# the independent OPC UA server of the NodeSet2 test (.ci/install-node-opcua.sh), and the test-only
# node packages that read recordings with @mcap/core (tests/js/install.sh).  The tests run on two
# workers (pytest-xdist), a test file to a worker: most of the suite waits on real processes.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo lint test bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/deltaplan demo

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

test: lint
	bash .ci/install-browser.sh
	bash .ci/install-node-opcua.sh
	bash tests/js/install.sh
	$(BIN)/python -m pytest -n 2 --dist loadfile

bench: $(STAMP)
	$(BIN)/python -m bench

clean:
	rm -rf $(VENV) out .mypy_cache .ruff_cache
