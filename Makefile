# Two commands from a fresh clone: `make reproduce` and `make test`.
# torch goes in first, pinned, so pip never resolves a CUDA build; GPU users override it:
#   make TORCH="torch==2.13.0 --index-url https://download.pytorch.org/whl/cu128" reproduce
PYTHON ?= python3
TORCH ?= torch==2.13.0
VENV := .venv
PY := $(VENV)/bin/python
PRESET ?= default
OUT ?= runs/reproduce
# glibc malloc settings measured to avoid allocator stalls in the batched simulator (README, "Speed").
export MALLOC_MMAP_THRESHOLD_ ?= 33554432
export MALLOC_TRIM_THRESHOLD_ ?= 4294967296
export MALLOC_TOP_PAD_ ?= 268435456

.PHONY: venv install dev reproduce test test-slow lint bench clean

$(VENV)/.torch:
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q $(TORCH)
	touch $@

$(VENV)/.install: $(VENV)/.torch pyproject.toml
	$(PY) -m pip install -q -e .
	touch $@

$(VENV)/.dev: $(VENV)/.install
	$(PY) -m pip install -q -e '.[dev]'
	touch $@

install: $(VENV)/.install
dev: $(VENV)/.dev

reproduce: $(VENV)/.install
	$(VENV)/bin/flysquirrel reproduce --preset $(PRESET) --out $(OUT)

test: $(VENV)/.dev
	$(PY) -m ruff check flysquirrel tests
	$(PY) -m pytest -q

test-slow: $(VENV)/.dev
	$(PY) -m pytest -q -m slow

bench: $(VENV)/.install
	$(VENV)/bin/flysquirrel bench sim

clean:
	rm -rf $(VENV) build *.egg-info
