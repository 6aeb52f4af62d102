# Build, code generation and test entry points.  Works on a fresh clone:
# the first target that needs Python creates $(VENV) and installs the project.

VENV ?= .venv
PY = $(VENV)/bin/python
# python3.11 is the supported interpreter; any python3 >= 3.11 also works.
PYTHON ?= $(shell command -v python3.11 || command -v python3)

PROTOS := $(wildcard proto/finemotion/v1/*.proto)
GEN_STAMP := finemotion/v1/.gen-stamp
BENCHES := $(wildcard bench/bench_*.py)

.PHONY: all venv gen test test-deep test-fast lint demo bench clean distclean

all: test

venv: $(VENV)/.stamp

# Reinstalls when the dependencies in pyproject.toml change.
$(VENV)/.stamp: pyproject.toml constraints.txt
	@test -x $(PY) || { test -n "$(PYTHON)" || { echo "python3.11 or python3 not found" >&2; exit 1; }; \
		$(PYTHON) -m venv $(VENV); }
	$(PY) -m pip install -q --disable-pip-version-check -c constraints.txt -e ".[plot,progress,test,gen,lint,cad,mujoco,ray]"
	@touch $@

# One protoc run for all protos (they import each other); the stamp makes it
# rerun whenever any .proto changes.
gen: $(GEN_STAMP)

$(GEN_STAMP): $(VENV)/.stamp $(PROTOS)
	$(PY) -m grpc_tools.protoc -I proto --python_out=. --pyi_out=. --grpc_python_out=. $(PROTOS)
	@touch $@

# Test files run in parallel, one worker per core (pytest-xdist); a file stays on
# one worker, so its module fixtures (planned strategies) are computed once.
# Every check runs; the cases marked `deep` (the same check on further tasks,
# scales and variants) wait for test-deep, which keeps CI within its time.
test: gen
	$(PY) -m pytest -q -n auto --dist loadfile --durations=15 -m "not deep"

# Everything, the deep cases included (about twice as long as `make test`).
test-deep: gen
	$(PY) -m pytest -q -n auto --dist loadfile --durations=15

# The inner loop: everything but the wheel/container builds and the long
# adversarial and scale matrices (CI runs the full suite).
test-fast: gen
	$(PY) -m pytest -q -x --ignore=tests/test_wheel.py --ignore=tests/test_container.py \
		--ignore=tests/test_checker_adversarial.py --ignore=tests/test_scale.py

# ruff (lint, and the formatter as a check; pyproject.toml [tool.ruff]) on the
# Python code, mypy on the files [tool.mypy] lists (the core, the model, the
# executor), buf lint on the API.
lint: venv
	$(PY) -m ruff check finemotion tests bench tools
	$(PY) -m ruff format --check finemotion tests bench tools
	$(PY) -m mypy
	tools/proto-lint.sh

demo: gen
	$(PY) -m finemotion demo

bench: gen
	@test -n "$(BENCHES)" || echo "no benchmarks in bench/"
	@set -e; for b in $(BENCHES); do echo "== $$b"; $(PY) $$b; done

clean:
	rm -f $(GEN_STAMP)
	rm -rf .pytest_cache .mypy_cache .hypothesis out build dist *.egg-info
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
