# The two commands of README.md: `make quickstart` and `make test`. Both install into .venv first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install quickstart test bench clean

install: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

quickstart: install
	$(BIN)/mtbrl quickstart

test: install
	$(BIN)/python -m pytest -q --durations=20 tests

bench: install
	$(BIN)/python bench/bench_teachers.py
	$(BIN)/python bench/bench_distill.py
	$(BIN)/python bench/bench_relabel.py

clean:
	rm -rf runs results .pytest_cache
