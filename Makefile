# Two commands do all the set-up on a fresh machine (each installs what it needs first):
#   make demo   -- the demo reproduction on the embedded synthetic world (dvc repro)
#   make test   -- the test suite
VENV ?= .venv
PYTHON ?= python3
STAMP := $(VENV)/.installed

.PHONY: install demo test lint

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q torch==2.14.1 torchvision==0.29.1 -e ".[dev]"
	$(VENV)/bin/python tools/plots_offline.py
	touch $(STAMP)

install: $(STAMP)

# make demo's own wall time (the install included), CPU and commit go to reports/demo/make-demo.json,
# committed with the tables.
demo:
	start=$$(date +%s) && make --no-print-directory VENV=$(VENV) PYTHON=$(PYTHON) install && PATH="$(abspath $(VENV))/bin:$$PATH" dvc repro \
	  && $(VENV)/bin/akgvp wall-time --since $$start --command "make demo" --out reports/demo/make-demo.json

test: install
	HF_HUB_OFFLINE=1 $(VENV)/bin/python -m pytest -q

lint: install
	$(VENV)/bin/ruff check akgvp tests benchmarks
