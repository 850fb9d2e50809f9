# Set-up and the project's two commands. Both create .venv if it is missing and
# re-install only when pyproject.toml or constraints.txt changed.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# Ray RLlib (the [distributed] extra) pins an older gymnasium (1.2.2) than the
# newest the package takes (.venv gets it), so it has a venv of its own, with the
# same torch pin; `make test` runs the envs' own tests and the RLlib test there too.
RLLIB_VENV := .venv-rllib
RLLIB_PY := $(RLLIB_VENV)/bin/python
RLLIB_STAMP := $(RLLIB_VENV)/.installed
RLLIB_TESTS := tests/test_envs.py tests/test_vector.py tests/test_envs3d.py tests/test_rllib.py

.PHONY: test demo install install-rllib lint clean clean-cache

install: $(STAMP)

install-rllib: $(RLLIB_STAMP)

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt -e '.[dev]'
	touch $(STAMP)

$(RLLIB_STAMP): pyproject.toml constraints.txt constraints-rllib.txt
	test -x $(RLLIB_PY) || $(PYTHON) -m venv $(RLLIB_VENV)
	$(RLLIB_PY) -m pip install --quiet --upgrade pip
	$(RLLIB_PY) -m pip install --quiet -c constraints.txt -c constraints-rllib.txt \
		-e '.[all,distributed,test]'
	touch $(RLLIB_STAMP)

# The whole suite in .venv (tests/test_rllib.py skips there: no Ray), then the envs'
# tests on RLlib's gymnasium and the RLlib test in .venv-rllib.
test: $(STAMP) $(RLLIB_STAMP)
	$(PY) -m pytest -q
	$(RLLIB_PY) -m pytest -q $(RLLIB_TESTS)

# The main job: the paper's reduced sphere, then PPO on Push-v0 (1.2M steps on the native
# batch, about 2.5 minutes of training on 2 cores), evaluated against the random policy on
# the same 100 episodes.
DEMO_RUN := runs/demo_push
demo: $(STAMP)
	$(VENV)/bin/gradelastic mesh --shape ball --dim 3 --size 10
	mkdir -p runs
	$(VENV)/bin/gradelastic mesh --shape ball --dim 2 --size 32 --png runs/demo_mesh_ball2d.png
	rm -rf $(DEMO_RUN)
	$(PY) -m agents.train --config configs/agents/push_ppo.yaml --run-name demo_push
	$(PY) -m agents.evaluate $(DEMO_RUN) --episodes 100 --policy random
	$(PY) -m agents.evaluate $(DEMO_RUN) --episodes 100 --deterministic --video

lint: $(STAMP)
	$(VENV)/bin/ruff check .

# numba's cache (cache=True): a kernel that calls another module's kernels is keyed
# on their sources too (gradelastic_env/sim/numba_cache.py), so an edit recompiles
# what it must; this drops the whole cache by hand.
clean-cache:
	find gradelastic_env -name '*.nbi' -delete -o -name '*.nbc' -delete

clean: clean-cache
	rm -rf $(VENV) $(RLLIB_VENV) build *.egg-info
