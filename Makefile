# Everyday commands. `make train` and `make test` set up .venv on a fresh clone first:
# torch is installed pinned (CPU build) before the project, so no CUDA build is ever pulled.
VENV ?= .venv
PY := $(VENV)/bin/python
TORCH_PIN ?= torch==2.13.0
# The main job: ETGL-DDPG (perfect model) learns U-maze in about five minutes on one core,
# ending at eval success 1.0 (examples/configs/quickstart-umaze.toml says how it differs from
# the thesis's protocol); the run folder, with success_curve.png, lands in runs/.
TRAIN_ARGS ?= --config examples/configs/quickstart-umaze.toml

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
