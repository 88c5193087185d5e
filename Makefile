# The two entry points of README.md: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
# torch/torchvision first and pinned: these releases lie on the development machine's disk,
# and an unpinned torch would pull a multi-GB CUDA build from the network.
TORCH_PINS := torch==2.14.1 torchvision==0.29.1

# make demo: the shipped quality network on three real CamVid test frames (no training); where
# ../shared/data is absent, the generated-scenes demo (selseg demo: trains a tiny network)
DEMO_NETWORK := camvid-idd-quality
DEMO_FRAMES := $(addprefix ../shared/data/camvid/test/,0001TP_008550.jpg 0001TP_010020.jpg Seq05VD_f02610.jpg)

.PHONY: demo demo-train test install clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(VENV)/.installed-test: $(BIN)/python pyproject.toml
	$(BIN)/pip install --quiet --no-cache-dir $(TORCH_PINS)
	$(BIN)/pip install --quiet --no-cache-dir -e ".[test]"
	touch $@

install: $(VENV)/.installed-test

demo: install
	@if [ -f "$(firstword $(DEMO_FRAMES))" ]; then \
		$(BIN)/selseg predict --checkpoint $(DEMO_NETWORK) $(DEMO_FRAMES) --out runs/demo-predict --overwrite \
			--resize 360 480 --score max_softmax --coverage 0.8 \
			&& echo "selseg: masks and overlays in runs/demo-predict/ (*_overlay.png: magenta = rejected)"; \
	else \
		echo "no CamVid frames at ../shared/data/camvid/test: the generated-scenes demo instead"; \
		$(BIN)/selseg demo; \
	fi

demo-train: install
	$(BIN)/selseg demo

test: install
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) runs
