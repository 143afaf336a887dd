# cabletow — `make sim` and `make test` work from nothing on a fresh machine.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: sim test test-quick bench clean venv sysdeps golden

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,bench]'
	touch $(STAMP)

venv: $(STAMP)

# System tools some tests need (Debian): systemd-analyze (tests/ops/test_systemd_units.py),
# xvfb-run + a JDK with AWT (tests/ops/test_spy.py: lcm-spy under Xvfb), iproute2 (netns).
APT_PKGS_FOR := systemd-analyze:systemd xvfb-run:xvfb xauth:xauth javac:openjdk-17-jdk ip:iproute2 tc:iproute2

sysdeps:
	@need=""; for pair in $(APT_PKGS_FOR); do \
	  command -v "$${pair%%:*}" >/dev/null 2>&1 || need="$$need $${pair#*:}"; done; \
	if [ -n "$$need" ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $$need; \
	  else echo "missing system packages, run: sudo apt-get install -y$$need" >&2; exit 1; fi; \
	fi

sim: $(STAMP)
	$(VENV)/bin/cabletow sim indoor

test: $(STAMP) sysdeps
	$(PY) -m pytest -q -p no:cacheprovider

test-quick: $(STAMP) sysdeps
	$(PY) -m pytest -q -m "not slow"

# Regenerate the replay suite's golden logs (a deliberate step: review why outputs changed).
golden: $(STAMP)
	$(PY) -m tests.replay.golden

bench: $(STAMP)
	$(VENV)/bin/cabletow bench --json logs/bench.json

clean:
	rm -rf $(VENV) build *.egg-info
