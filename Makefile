# ego_lightning — every target that needs the virtual environment depends on `install`.
PYTHON ?= python3
VENV ?= .venv
# The pinned pair installed first; override e.g. `make install TORCH_PAIR="torch==2.11.0 torchvision==0.26.0"`.
TORCH_PAIR ?= torch==2.14.1 torchvision==0.29.1
PY := $(VENV)/bin/python
STAMP := $(VENV)/.ego_lightning-installed

.PHONY: install train test lint bench tables clean

install: $(STAMP)

$(STAMP): pyproject.toml Makefile
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q $(TORCH_PAIR)
	$(PY) -m pip install -q -e '.[dev,launchers]'
	touch $(STAMP)

train: install
	$(PY) -m ego_lightning.train +experiment=k10

test: install
	$(PY) -m pytest -q --durations=15

lint: install
	$(VENV)/bin/ruff check ego_lightning tests benchmarks

# one report: outputs/bench/bench.json and bench.md (printed too); the bench_*.py scripts give each part in detail
bench: install
	$(PY) benchmarks/report.py

tables: install
	$(PY) -m ego_lightning.tables

clean:
	rm -rf build dist *.egg-info .pytest_cache .ruff_cache
	find . -path ./$(VENV) -prune -o -path ./outputs -prune -o -name __pycache__ -type d -exec rm -rf {} +
