# The two commands: `make report` (the main job) and `make test`. Both set everything up.
SHELL := /bin/bash
PYTHON ?= python3
VENV ?= .venv
REPORT ?= build/report
SHARED_DATA := $(abspath ../shared/datasets)
export VOLUMELIGHT_DATA ?= $(if $(wildcard $(SHARED_DATA)/README.md),$(SHARED_DATA))

.PHONY: setup report test lint clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml tools/bootstrap.sh
	tools/bootstrap.sh
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install -q --upgrade pip
	$(VENV)/bin/python -m pip install -q -e '.[test,viewer]'
	touch $@

report: setup
	$(VENV)/bin/volumelight report --suite quick -o $(REPORT)

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy
	$(VENV)/bin/python tools/check_house.py

test: lint
	tools/bootstrap.sh --browser --viewer --data
	$(VENV)/bin/python -m pytest

clean:
	rm -rf build $(VENV)
