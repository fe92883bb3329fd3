# Two commands set up a fresh machine: `make demo` and `make test`.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed

.PHONY: demo test test-all test-render bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q -e '.[test,reference]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/lfsim demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-render: $(STAMP)
	$(BIN)/python -m pytest -m render

test-all: $(STAMP)
	$(BIN)/python -m pytest -m ''

clean:
	rm -rf $(VENV) build *.egg-info
