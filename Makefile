# Two entry points: `make demo` (set up, run the main job) and `make test` (set up, lint, test).
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
export MUJOCO_GL ?= disable

.PHONY: demo test lint check reproduce clean

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/fjmj run scenarios/paper_2link.toml

reproduce: $(STAMP)
	$(BIN)/fjmj reproduce --out docs

check: $(STAMP)
	$(BIN)/fjmj check

lint: $(STAMP)
	$(BIN)/ruff check .

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis
