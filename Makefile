# The two set-up commands of the README: `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
PYTEST := $(PY) -m pytest

.PHONY: run test test-slow bench lint reproduce notebooks lock clean

# The exact stack of requirements.lock; the package itself (editable) on top, its
# pyproject ranges checked against those pins by the same pip call.
$(STAMP): pyproject.toml requirements.lock
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.lock -e '.[test]'
	$(PY) scripts/compile_kernels.py
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/crover run

# Unit and integration tests; benchmarks and slow checks are deselected.  They run in
# TEST_WORKERS processes (pytest-xdist; 2: the CI machine's cores), each test on its own,
# each process (and what it starts: notebook kernels, `crover` runs) on one thread of
# numba and BLAS: with numba's two threads in each of two workers the cores were
# oversubscribed and a parallel loop waited at its barrier for a descheduled thread
# (notebook 04 took 52 s beside the other worker, 17 s alone).
TEST_WORKERS ?= 2
TEST_THREADS := NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
test: $(STAMP)
	$(TEST_THREADS) $(PYTEST) -q -m "not slow" --ignore=tests/benchmarks -p no:cacheprovider -n $(TEST_WORKERS)

test-slow: $(STAMP)
	$(PYTEST) -q -m slow --ignore=tests/benchmarks -p no:cacheprovider

bench: $(STAMP)
	$(PYTEST) -q tests/benchmarks --benchmark-only --benchmark-columns=min,median,mean,max,rounds -p no:cacheprovider

# The paper's tables and figures into results/ (hours; resumable: finished runs are kept).
# Slices: make reproduce REPRODUCE_ARGS="--only table2 --max-robots 250"; stale runs are
# flagged unless REPRODUCE_ARGS has --rerun-stale; --list shows what is done and stale.
REPRODUCE_ARGS ?=
reproduce: $(STAMP)
	$(VENV)/bin/crover reproduce --progress $(REPRODUCE_ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check crover_opt tests

# The committed notebooks, executed in place at full size so that they carry their outputs
# (figures included); tests/integration/test_notebooks.py runs them at small size.
notebooks: $(STAMP)
	$(PY) scripts/execute_notebooks.py notebooks/*.ipynb

# After a deliberate upgrade of the stack: the exact pins of what .venv holds now.
lock: $(STAMP)
	{ sed -n '1,3p' requirements.lock; $(PY) -m pip freeze --exclude-editable \
	  | grep -v '^crover'; } > requirements.lock.new && mv requirements.lock.new requirements.lock

clean:
	rm -rf $(VENV) build *.egg-info
