# Set-up and the two README commands. Everything installs into .venv from the project's files.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: setup demo test lint clean

$(STAMP): setup.py package.xml
	python3 -m venv $(VENV)
	# torch first and pinned: it is the local CPU build; an unpinned torch pulls a CUDA build.
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[ros,dev]'
	touch $(STAMP)

setup: $(STAMP)

# The main job: the simulated cell (every node its own process) picking shoes with the shipped
# models; prints the success rate and the per-stage latencies.
demo: $(STAMP)
	$(VENV)/bin/ptpnet cell --picks 20 --seed 0

lint: $(STAMP)
	$(VENV)/bin/ruff check .

test: lint
	$(VENV)/bin/pytest

clean:
	rm -rf $(VENV) build install log out
