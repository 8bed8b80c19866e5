# Quick start:  make run   (set up .venv and run the quick benchmark)
#               make test  (set up .venv and run the tests)
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin

.PHONY: setup run test test-all lint docs release-check browser-check bench easy-classic

$(BIN)/alice-il: pyproject.toml
	@command -v $(PY) >/dev/null 2>&1 || { echo "need Python 3.11 as $(PY) (set PY=...)"; exit 1; }
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[dev,ray,minari,rliable]'
	touch $(BIN)/alice-il

setup: $(BIN)/alice-il

run: setup
	$(BIN)/alice-il bench quick

test: setup
	$(BIN)/ruff check src tests benchmarks tools
	$(BIN)/mypy
	$(BIN)/lint-imports
	$(BIN)/mkdocs build --strict --quiet
	$(BIN)/python -m pytest -q -n 2 --dist loadfile  # the machine's 2 cores; a file's tests stay on one worker

test-all: setup
	$(BIN)/python -m pytest -q -m ''

lint: setup
	$(BIN)/ruff check src tests benchmarks tools
	$(BIN)/mypy

docs: setup
	$(BIN)/python tools/gen_docs.py
	$(BIN)/mkdocs build --strict

# before a release (not in `make test`): every shipped reference row is current for the installed code
release-check: setup
	$(BIN)/python tools/release_check.py

# the results page in headless Chromium (needs /usr/bin/chromium: apt-get install chromium)
browser-check: setup
	$(BIN)/python -m pip install -q -e '.[browser]'
	$(BIN)/python tools/browser_check.py

easy-classic: setup
	$(BIN)/alice-il bench easy-classic

bench: setup
	$(BIN)/python benchmarks/run_all.py
