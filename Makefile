# The two set-up commands of posekit (see README):
#   make demo   create/refresh .venv and run the built-in scenario (no data needed)
#   make test   create/refresh .venv, type-check src/posekit (mypy) and run the test suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.posekit-installed

.PHONY: demo test bench peers clean

$(STAMP): pyproject.toml
	$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "posekit needs Python >= 3.11"'
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	MPLBACKEND=Agg $(BIN)/posekit demo

test: $(STAMP)
	$(BIN)/python -m mypy
	MPLBACKEND=Agg $(BIN)/python -m pytest -q

peers: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[peers]'

bench: peers
	MPLBACKEND=Agg $(BIN)/python -m bench.run_all

clean:
	rm -rf $(VENV) results .pytest_cache
