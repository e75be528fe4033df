# The two set-up commands of the README: `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
PYTEST := $(PY) -m pytest

.PHONY: run test test-slow bench lint reproduce clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/crover run

# Unit and integration tests; benchmarks and slow checks are deselected.
test: $(STAMP)
	$(PYTEST) -q -m "not slow" --ignore=tests/benchmarks -p no:cacheprovider

test-slow: $(STAMP)
	$(PYTEST) -q -m slow --ignore=tests/benchmarks -p no:cacheprovider

bench: $(STAMP)
	$(PYTEST) -q tests/benchmarks --benchmark-only --benchmark-columns=min,median,mean,max,rounds -p no:cacheprovider

reproduce: $(STAMP)
	$(VENV)/bin/crover reproduce --progress

lint: $(STAMP)
	$(VENV)/bin/ruff check crover_opt tests

clean:
	rm -rf $(VENV) build *.egg-info
