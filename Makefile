# The two commands of README.md: `make quickstart` and `make test`. Both install into .venv first,
# from the exact versions in requirements-lock.txt (the ones the suite and the README were measured
# with). `make lock` re-resolves the declared ranges of pyproject.toml and rewrites that file.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
LOCK := requirements-lock.txt
PIP_VERSION := 26.3.1
# make test runs the suite in TEST_WORKERS pytest processes (pytest-xdist), a test file to each
# in turn (--dist loadfile: a module's fixtures, such as the notebooks' tiny sweep, are built once).
# Each process has its own 2-CPU local Ray cluster and tiny workspace. TEST_WORKERS=0 runs it in
# one process (so does an empty one).
TEST_WORKERS ?= 2
PYTEST_WORKERS = $(if $(filter-out 0,$(strip $(TEST_WORKERS))),-n $(strip $(TEST_WORKERS)) --dist loadfile)

.PHONY: install quickstart test margins bench lock clean

install: $(STAMP)

$(STAMP): pyproject.toml $(LOCK)
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet pip==$(PIP_VERSION)
	$(BIN)/python -m pip install --quiet -c $(LOCK) -e '.[dev]'
	@touch $(STAMP)

quickstart: install
	$(BIN)/mtbrl quickstart

test: install
	$(BIN)/python -m pytest -q $(PYTEST_WORKERS) --durations=20 tests

# The tests that assert learning, over seeds 0-2, and how far each measured value sits from its
# bound (value/bound: below 1 passes; the smaller, the wider the margin).
margins: install
	rm -f .margins.jsonl
	for s in 0 1 2; do MTBRL_TEST_SEED=$$s MTBRL_MARGIN_LOG=$(CURDIR)/.margins.jsonl \
	  $(BIN)/python -m pytest -q $(PYTEST_WORKERS) -p no:cacheprovider -m learning tests || exit 1; done
	$(BIN)/python tests/learning.py .margins.jsonl

bench: install
	$(BIN)/python bench/bench_teachers.py
	$(BIN)/python bench/bench_distill.py
	$(BIN)/python bench/bench_relabel.py
	$(BIN)/python bench/bench_cbcq.py

# A fresh venv with the newest versions pyproject.toml allows; its freeze becomes the lock
# (torch without its local build tag, so the CPU and CUDA builds of one release both match).
lock:
	rm -rf .lock-venv
	$(PYTHON) -m venv .lock-venv
	.lock-venv/bin/python -m pip install --quiet pip==$(PIP_VERSION)
	.lock-venv/bin/python -m pip install --quiet -e '.[dev]'
	{ echo "# Exact versions mtbrl was tested with (python $$(.lock-venv/bin/python -c 'import platform; print(platform.python_version())'), $$(date -u +%F))."; \
	  echo "# Used as pip constraints by make install; refresh with make lock."; \
	  .lock-venv/bin/python -m pip freeze --exclude-editable | sed -E 's/^(torch==[^+]*)\+.*/\1/'; } > $(LOCK).tmp
	mv $(LOCK).tmp $(LOCK)
	rm -rf .lock-venv
	@echo "wrote $(LOCK): $$(grep -vc '^#' $(LOCK)) pinned packages"

clean:
	rm -rf runs results .pytest_cache
