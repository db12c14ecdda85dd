# Everyday commands. `make train` and `make test` set up .venv on a fresh clone first:
# torch is installed pinned before the project (TORCH_PIN: add an --index-url for the CPU build
# where the index would give a CUDA build), so no CUDA build is pulled by the project.
VENV ?= .venv
PY := $(VENV)/bin/python
TORCH_PIN ?= torch==2.13.0
# The main job: ETGL-DDPG (perfect model) learns U-maze in 5-24 minutes of one core (by CPU, load)
# (README: k of 10 seeds, on which CPU; examples/configs/quickstart-umaze.toml says how it
# differs from the thesis's protocol); the run folder, with success_curve.png, lands in runs/.
TRAIN_ARGS ?= --config examples/configs/quickstart-umaze.toml

.PHONY: setup setup-metaworld train test test-metaworld results lint format bench clean lock lock-metaworld

setup: $(VENV)/.installed

# requirements.lock: the exact versions every measured number was made with (make lock).
$(VENV)/.installed: pyproject.toml requirements.lock
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet $(TORCH_PIN)
	$(PY) -m pip install --quiet -c requirements.lock -e '.[dev]'
	touch $@

# Upgrade the locked versions on purpose: the newest releases the project admits, installed in a
# scratch venv (a fresh mktemp folder, removed however the recipe ends) beside torch and frozen
# into requirements.lock (then rerun what docs/results.md quotes).
lock:
	set -e; venv=$$(mktemp -d "$${TMPDIR:-/tmp}/etgl-lock.XXXXXX"); \
	trap 'rm -rf "$$venv" requirements.lock.new' EXIT; \
	python3 -m venv "$$venv"; \
	"$$venv/bin/python" -m pip install --quiet $(TORCH_PIN); \
	"$$venv/bin/python" -m pip install --quiet -e '.[dev]'; \
	"$$venv/bin/python" -m pip freeze --exclude-editable > "$$venv/frozen.txt"; \
	{ sed -n '/^#/p' requirements.lock; grep -v -i '^torch==' "$$venv/frozen.txt"; } \
	    > requirements.lock.new; \
	mv requirements.lock.new requirements.lock

# Meta-World (and Fetch) need MuJoCo 3.3.0, which metaworld pins: their own venv, beside .venv.
MW_VENV ?= .venv-metaworld
MW_PY := $(MW_VENV)/bin/python
setup-metaworld: $(MW_VENV)/.installed

$(MW_VENV)/.installed: pyproject.toml requirements-metaworld.lock
	test -x $(MW_PY) || python3 -m venv $(MW_VENV)
	$(MW_PY) -m pip install --quiet $(TORCH_PIN)
	$(MW_PY) -m pip install --quiet -c requirements-metaworld.lock -e '.[metaworld]' pytest
	touch $@

# requirements-metaworld.lock: requirements.lock with its MuJoCo swapped for the one metaworld pins
# (in a scratch venv as `make lock`'s).
lock-metaworld:
	set -e; venv=$$(mktemp -d "$${TMPDIR:-/tmp}/etgl-lock.XXXXXX"); \
	trap 'rm -rf "$$venv" requirements-metaworld.lock.new' EXIT; \
	python3 -m venv "$$venv"; \
	"$$venv/bin/python" -m pip install --quiet $(TORCH_PIN); \
	grep -v -i -E '^(mujoco[a-z-]*|websockets)==' requirements.lock > "$$venv/base.lock"; \
	"$$venv/bin/python" -m pip install --quiet -c "$$venv/base.lock" -e '.[metaworld]' pytest; \
	"$$venv/bin/python" -m pip freeze --exclude-editable > "$$venv/frozen.txt"; \
	{ sed -n '/^#/p' requirements-metaworld.lock; grep -v -i '^torch==' "$$venv/frozen.txt"; } \
	    > requirements-metaworld.lock.new; \
	mv requirements-metaworld.lock.new requirements-metaworld.lock

train: setup
	$(VENV)/bin/etgl train $(TRAIN_ARGS)

# The whole suite, then the Meta-World and Fetch tests in their own venv (they must run there).
test: setup setup-metaworld
	$(VENV)/bin/pytest -q
	ETGL_REQUIRE_METAWORLD=1 $(MW_VENV)/bin/pytest -q -p no:cacheprovider tests/test_metaworld.py

# docs/results.md's tables and figures (and the README's main-job figure) from results/.
results: setup
	$(PY) benchmarks/results_page.py

test-metaworld: setup-metaworld
	ETGL_REQUIRE_METAWORLD=1 $(MW_VENV)/bin/pytest -q -p no:cacheprovider tests/test_metaworld.py

lint: setup
	$(VENV)/bin/ruff check .

format: setup
	$(VENV)/bin/ruff format .

bench: setup
	$(PY) benchmarks/bench_ddpg_vs_sb3.py

clean:
	rm -rf $(VENV) $(MW_VENV) runs .pytest_cache .ruff_cache
