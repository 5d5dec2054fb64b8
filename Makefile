# Two commands: `make demo` and `make test`. Both set up everything on a fresh machine first.
VENV   ?= .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
STAMP  := $(VENV)/.anyviewmeter-installed

.PHONY: demo test install bench clean

demo: $(STAMP)
	$(VENV)/bin/anyview demo

test: $(STAMP)
	$(PY) -m pytest

install: $(STAMP)

$(STAMP): pyproject.toml scripts/setup_system.sh
	bash scripts/setup_system.sh
	test -x $(PY) || python3 -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	@# torch first: 2.13.0 is the CPU build on local disk; any torch already present is kept.
	$(PY) -c "import torch" 2>/dev/null || $(PIP) install -q torch==2.13.0
	$(PIP) install -q -e '.[dev]'
	$(PIP) install -q --no-deps 'aprilgrid==0.5.0'
	@# sapien declares opencv-python; two OpenCV builds in one venv crash: keep only the headless one.
	$(PIP) uninstall -q -y opencv-python opencv-python-headless 2>/dev/null || true
	$(PIP) install -q --no-deps --force-reinstall 'opencv-python-headless==4.11.0.86'
	@# torchvision breaks transformers' imports here (no CPU build): never keep it.
	$(PIP) uninstall -q -y torchvision 2>/dev/null || true
	touch $(STAMP)

bench: $(STAMP)
	$(PY) bench/bench_rigtools.py

clean:
	rm -rf $(VENV) build *.egg-info
