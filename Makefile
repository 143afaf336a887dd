# cabletow — `make sim` and `make test` work from nothing on a fresh machine.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: sim test test-quick bench clean venv

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,bench]'
	touch $(STAMP)

venv: $(STAMP)

sim: $(STAMP)
	$(VENV)/bin/cabletow sim indoor

test: $(STAMP)
	$(PY) -m pytest -q -p no:cacheprovider

test-quick: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

bench: $(STAMP)
	$(VENV)/bin/cabletow bench --json logs/bench.json

clean:
	rm -rf $(VENV) build *.egg-info
