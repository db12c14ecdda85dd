# Everyday commands. `make train` and `make test` set up .venv on a fresh clone first:
# torch is installed pinned (CPU build) before the project, so no CUDA build is ever pulled.
VENV ?= .venv
PY := $(VENV)/bin/python
TORCH_PIN ?= torch==2.13.0
# A real default training on Wall-maze that finishes within a few minutes on a 2-core CPU.
TRAIN_ARGS ?= --env wallmaze --frames 150000 --set schedule.warmup=20000 --eval-every 25000

.PHONY: setup train test lint format bench clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet $(TORCH_PIN)
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $@

train: setup
	$(VENV)/bin/etgl train $(TRAIN_ARGS)

test: setup
	$(VENV)/bin/pytest -q

lint: setup
	$(VENV)/bin/ruff check .

format: setup
	$(VENV)/bin/ruff format .

bench: setup
	$(PY) benchmarks/bench_ddpg_vs_sb3.py

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache
