# Two commands do all set-up on a fresh machine (Python >= 3.10, make):
#   make demo   the paper's scenario end to end on python-can's in-process virtual bus
#   make test   the whole test suite, the SocketCAN tier included; it may apt-get install the
#               tier's user-mode-linux, kmod, can-utils (IMU_BENCH_INSTALL=1, root on Debian)
#   make check  the fast tier for everyday work: no SocketCAN, no slow tests, nothing installed
#   make slow   the slow tier: the mutation grid, the 50-seed noise campaign, the signal chaos (tens of minutes)
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp

.PHONY: demo test check slow venv wiredoc perf clean

$(STAMP): pyproject.toml
	@$(PYTHON) -m venv $(VENV) 2>/dev/null || { \
	  echo "python3 -m venv failed; installing python3-venv"; \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    (apt-get install -y -qq python3-venv || (apt-get update -qq && apt-get install -y -qq python3-venv)) >/dev/null && $(PYTHON) -m venv $(VENV); \
	  else echo "make: need the python3-venv package (run: sudo apt-get install python3-venv)"; exit 2; fi; }
	$(BIN)/python -m pip install -q --disable-pip-version-check --upgrade pip
	$(BIN)/python -m pip install -q --disable-pip-version-check -e '.[test]'
	@touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/imu-bench run paper-fig6-8 --out runs/demo --force

test: $(STAMP)
	IMU_BENCH_INSTALL=1 $(BIN)/python -m pytest -n 2 --dist loadgroup

slow: $(STAMP)
	$(BIN)/python -m pytest -m slow

check: $(STAMP)
	$(BIN)/python -m pytest -n 2 -m 'not socketcan and not slow'

wiredoc: $(STAMP)
	$(BIN)/imu-bench wiredoc

perf: $(STAMP)
	$(BIN)/imu-bench perf

clean:
	rm -rf $(VENV) runs build *.egg-info .pytest_cache .hypothesis
