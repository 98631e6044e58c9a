# The two commands of the README: `make run` and `make test`. Each installs what is missing.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
INSTALLED := $(VENV)/.installed
EXT := shm/_atomic$(shell $(PYTHON) -c "import sysconfig; print(sysconfig.get_config_var('EXT_SUFFIX'))")

.PHONY: run test build lint bench clean

$(INSTALLED): requirements.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	touch $(INSTALLED)

$(EXT): shm/_atomic.c setup.py $(INSTALLED)
	$(PY) setup.py --quiet build_ext --inplace

build: $(INSTALLED) $(EXT)

run: build
	$(PY) -m bench.transport

test: build
	$(PY) -m ruff check .
	$(PY) -m pytest

bench: build
	$(PY) -m bench.transport

clean:
	rm -rf build $(EXT) .pytest_cache .hypothesis
