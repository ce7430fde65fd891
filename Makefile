# Two commands do all the set-up on a fresh machine with Python 3.11 and pip:
#   make reproduce   -- create .venv, install, run the paper reproduction (quick preset)
#   make test        -- create .venv, install, run the unit tests and every notebook
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
JOBS   ?= 2

.PHONY: all install reproduce test unit notebooks lab bench clean

all: test

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# Pinned dependencies (requirements.lock), then the package itself in editable mode.
$(STAMP): requirements.lock pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements.lock
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	$(BIN)/python -m ipykernel install --sys-prefix --name python3 >/dev/null
	touch $(STAMP)

install: $(STAMP)

reproduce: $(STAMP)
	$(BIN)/igrl reproduce all --preset quick --out results

unit: $(STAMP)
	$(BIN)/python -m pytest tests -q -n $(JOBS)

notebooks: $(STAMP)
	$(BIN)/python -m pytest --nbval-lax notebooks -q -n $(JOBS) --dist loadfile -p no:cacheprovider

test: unit notebooks

lab: $(STAMP)
	$(BIN)/jupyter lab --notebook-dir=notebooks

bench: $(STAMP)
	$(BIN)/python benchmarks/env_speed.py

clean:
	rm -rf $(VENV) .pytest_cache results
