# bridge_pipeline: the README's commands.
#   make demo   install, generate the sample flight, run every stage, print where results are
#   make test   install, lint, run the tests
#   make ui     the Dagster UI (webserver + daemon) on http://127.0.0.1:3000, same instance
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin

export DAGSTER_HOME            ?= $(CURDIR)/.dagster_home
export BRIDGE_PIPELINE_LANDING ?= $(CURDIR)/data/landing
export BRIDGE_PIPELINE_STORE   ?= $(CURDIR)/data/store

.PHONY: install demo test test-fast lint ui bench clean

$(BIN)/.installed: pyproject.toml scripts/install-system-deps.sh
	scripts/install-system-deps.sh
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $@

install: $(BIN)/.installed

# chromium for the viewer's browser tests (root: apt-get; otherwise a warning, they skip)
$(BIN)/.test-deps: scripts/install-system-deps.sh
	scripts/install-system-deps.sh --test
	touch $@

$(DAGSTER_HOME)/dagster.yaml: dagster.yaml
	mkdir -p $(DAGSTER_HOME)
	cp dagster.yaml $@

demo: install $(DAGSTER_HOME)/dagster.yaml
	$(BIN)/bridge-pipeline demo

lint: install
	$(BIN)/ruff check .

test: install lint $(BIN)/.test-deps
	$(BIN)/python -m pytest

test-fast: install
	$(BIN)/python -m pytest -m "not slow"

UI_HOST ?= 127.0.0.1
ui: install $(DAGSTER_HOME)/dagster.yaml
	$(BIN)/dagster dev -h $(UI_HOST) -p 3000 -w workspace.yaml

bench: install
	for b in bench/bench_*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache *.egg-info
