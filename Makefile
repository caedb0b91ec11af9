# Two entry points: `make demo` (set up, run the main job) and `make test` (set up, lint, test).
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
LOCK := requirements-lock.txt
# pip itself, pinned (never upgraded blindly); the lock pins everything else, with hashes.
PIP_VERSION := 26.3.1
export MUJOCO_GL ?= disable

.PHONY: demo test lint check reproduce bench bench-speed leaderboard tune clean vulkan browser egl test-rl lock \
	lock-upgrade upgrade-check

# The venv: exactly the lock's versions (hash-checked), then fjmj itself without dependencies.
$(STAMP): $(LOCK) pyproject.toml
	python3 -m venv $(VENV)
	$(BIN)/python -m pip install --quiet pip==$(PIP_VERSION)
	$(BIN)/pip install --quiet --require-hashes -r $(LOCK)
	$(BIN)/pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

# The lock, from pyproject.toml, for CPython 3.11 on Linux x86-64 (uv is in the lock and
# resolves in seconds). `make lock` keeps the pinned versions that still satisfy pyproject.toml
# (after adding or changing a dependency); `make lock-upgrade` moves every package to the newest
# release that resolves. Then run a fresh clone's `make test` (README, "Dependencies").
UV_COMPILE = $(BIN)/uv pip compile pyproject.toml --extra test --python-version 3.11 \
	--python-platform x86_64-manylinux_2_28 --generate-hashes --quiet --output-file $(LOCK)
lock: $(STAMP)
	$(UV_COMPILE)
lock-upgrade: $(STAMP)
	$(UV_COMPILE) --upgrade

# Does fjmj still work on the newest releases, without the lock? A throwaway venv and a smoke
# subset; prints which package broke what (scripts/upgrade_check.py --help).
# RESOLUTION=lowest-direct checks the lower bounds; UPGRADE_ARGS=--beyond-caps lifts the caps.
RESOLUTION ?= highest
UPGRADE_ARGS ?=
upgrade-check: $(STAMP)
	$(BIN)/python scripts/upgrade_check.py --resolution $(RESOLUTION) $(UPGRADE_ARGS)

demo: $(STAMP)
	$(BIN)/fjmj run scenarios/paper_2link.toml

reproduce: $(STAMP)
	$(BIN)/fjmj reproduce --out docs

check: $(STAMP)
	$(BIN)/fjmj check

lint: $(STAMP)
	$(BIN)/ruff check .

# Software Vulkan (Mesa's lavapipe) for the headless Rerun viewer test; best effort off Debian.
vulkan:
	@if ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1; then :; \
	elif command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ]; then \
	  DEBIAN_FRONTEND=noninteractive apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
	    mesa-vulkan-drivers >/dev/null; \
	elif command -v apt-get >/dev/null 2>&1 && sudo -n true 2>/dev/null; then \
	  sudo -n env DEBIAN_FRONTEND=noninteractive apt-get update -qq && \
	  sudo -n env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
	    --no-install-recommends mesa-vulkan-drivers >/dev/null; \
	else echo "note: no software Vulkan driver; the headless viewer test will be skipped"; fi

# Headless Chromium and its driver for the leaderboard.html browser test; best effort off Debian.
browser:
	@if command -v chromium >/dev/null 2>&1 && command -v chromedriver >/dev/null 2>&1; then :; \
	elif command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ]; then \
	  DEBIAN_FRONTEND=noninteractive apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
	    chromium chromium-driver >/dev/null; \
	elif command -v apt-get >/dev/null 2>&1 && sudo -n true 2>/dev/null; then \
	  sudo -n env DEBIAN_FRONTEND=noninteractive apt-get update -qq && \
	  sudo -n env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
	    --no-install-recommends chromium chromium-driver >/dev/null; \
	else echo "note: no headless Chromium; the leaderboard.html browser test will be skipped"; fi

# Mesa's EGL (software rendering) for the environments' rgb_array frames; best effort off Debian.
egl:
	@if ls /usr/share/glvnd/egl_vendor.d/50_mesa.json >/dev/null 2>&1; then :; \
	elif command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ]; then \
	  DEBIAN_FRONTEND=noninteractive apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
	    libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null; \
	elif command -v apt-get >/dev/null 2>&1 && sudo -n true 2>/dev/null; then \
	  sudo -n env DEBIAN_FRONTEND=noninteractive apt-get update -qq && \
	  sudo -n env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
	    --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null; \
	else echo "note: no EGL; the rgb_array rendering test will be skipped"; fi

test: $(STAMP) vulkan browser egl
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

# Stable-Baselines3 on the environments (make_vec_env, PPO): not in `make test`, since PyPI's
# torch is the CUDA build (several GB; torch 2.13.0 is a CPU build on these machines); this
# installs SB3 and torch into the venv first.
test-rl: $(STAMP) egl
	$(BIN)/pip install -q torch==2.13.0 stable-baselines3
	$(BIN)/python -m pytest -q -p no:cacheprovider tests/test_envs_sb3.py

bench: $(STAMP)
	$(BIN)/python scripts/bench_recording.py

# The committed leaderboard: every entry, as published and tuned (the shipped gains, `make tune`),
# on every suite scenario, 10 episodes each, 2 processes. The copy in docs/ links each cell to
# its runs where this target leaves them (runs/leaderboard/runs/, not committed).
leaderboard: $(STAMP)
	$(BIN)/fjmj bench --gains --jobs 2 --out runs/leaderboard --command-line "make leaderboard" \
	  --against docs/leaderboard/results.json
	cp runs/leaderboard/leaderboard.md docs/leaderboard.md
	sed 's|href="runs/|href="../runs/leaderboard/runs/|g' runs/leaderboard/leaderboard.html \
	  > docs/leaderboard.html
	rm -rf docs/leaderboard && cp -r runs/leaderboard/leaderboard docs/leaderboard
	cp runs/leaderboard/results.csv runs/leaderboard/results.json docs/leaderboard/

# Every law tuned with the same budget, sampler and seed on scenarios/tuning (never the suite):
# the gains files `fjmj bench --gains` reads, and docs/tuning.md.
TUNED := paper,pd_gravity,singular_perturbation,feedback_linearization,feedback_linearization_ndo,dsc_model
tune: $(STAMP)
	$(BIN)/fjmj tune $(TUNED) --budget 60 --sampler tpe --seed 0 --jobs 2 \
	  --out src/fjmj/data/tuned --report docs/tuning.md --command-line "make tune"

# Closed-loop speed vs a bare mj_step loop (single_run_ratio, recording_ratio, ...); --json too.
bench-speed: $(STAMP)
	$(BIN)/python scripts/bench_speed.py

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis
