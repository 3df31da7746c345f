# GEA Suite: `make setup` installs everything (venv at .venv/, Debian packages for headless
# rendering), `make test` runs the default test suite, `make demo` runs the smoke leaderboard
# (expert, the embedded GEA gea:generalist, an SB3 PPO specialist, random).
VENV ?= .venv
PY := $(VENV)/bin/python
EXTRAS ?= all,dev

.PHONY: setup system-deps venv test test-slow lint demo clean

setup: system-deps venv

system-deps:
	bash scripts/install-system-deps.sh

venv:
	test -x $(PY) || python3.11 -m venv $(VENV) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[$(EXTRAS)]"
	# Procgen (see pyproject's procgen extra): the packages whose declared pins conflict.
	$(PY) -m pip install -q --no-deps procgen2==0.10.7 gym3==0.3.3

test:
	MUJOCO_GL=egl SDL_VIDEODRIVER=dummy $(PY) -m pytest -q

test-slow:
	MUJOCO_GL=egl SDL_VIDEODRIVER=dummy $(PY) -m pytest -q -m slow

lint:
	$(VENV)/bin/ruff check .
	$(VENV)/bin/lint-imports   # the layers of pyproject's [tool.importlinter]

demo:
	MUJOCO_GL=egl $(VENV)/bin/gea-leaderboard run --agent expert --suite smoke --out runs/smoke-expert
	MUJOCO_GL=egl $(VENV)/bin/gea-leaderboard run --agent random --suite smoke --out runs/smoke-random
	# The embedded GEA generalist (gea:generalist) was trained on BabyAI, Meta-World, highway, LangR and the three
	# Home benchmarks (HomePick, HomePlace, HomeNav): every domain of the smoke suite; and on MiniWoB (not in the suite).
	MUJOCO_GL=egl $(VENV)/bin/gea-leaderboard run --agent gea:generalist --label "GEA (BabyAI, Meta-World, highway, LangR, Home, MiniWoB)" \
		--suite smoke --batch-size 2 --out runs/smoke-gea
	# The SB3 specialist knows one level only (gea_agent/checkpoints/sb3-babyai-GoToRedBallNoDists-ppo).
	$(VENV)/bin/gea-leaderboard run --agent sb3:babyai-GoToRedBallNoDists-ppo,sample --label "PPO (SB3)" \
		--benchmarks babyai --tasks GoToRedBallNoDists --episodes 2 --out runs/smoke-ppo
	$(VENV)/bin/gea-leaderboard compare runs/smoke-expert runs/smoke-gea runs/smoke-ppo runs/smoke-random \
		--out runs/smoke-compare

clean:
	rm -rf $(VENV) runs .pytest_cache
