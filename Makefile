# The two entry points of README.md: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
# torch/torchvision first and pinned: these releases lie on the development machine's disk,
# and an unpinned torch would pull a multi-GB CUDA build from the network.
TORCH_PINS := torch==2.14.1 torchvision==0.29.1

.PHONY: demo test install clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(VENV)/.installed-test: $(BIN)/python pyproject.toml
	$(BIN)/pip install --quiet --no-cache-dir $(TORCH_PINS)
	$(BIN)/pip install --quiet --no-cache-dir -e ".[test]"
	touch $@

install: $(VENV)/.installed-test

demo: install
	$(BIN)/selseg demo

test: install
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) runs
