# Every target bootstraps its own virtual environment from constraints.txt.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-slow lint format bench docs clean

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet -c constraints.txt -e '.[dev]'
	touch $(STAMP)

run: $(STAMP)  ## the main job: the paper reproduced end to end (results/reproduce.md)
	OPENBLAS_NUM_THREADS=1 $(BIN)/softarm reproduce --out results

# small BLAS problems: threads only add contention on 2 shared cores
test: $(STAMP)  ## the fast test suite
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest -q

test-slow: $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest -q -m slow

lint: $(STAMP)
	$(BIN)/ruff check soft_shape_envs agents tests examples docs/gen docs/extending
	$(BIN)/ruff format --check soft_shape_envs agents tests examples docs/gen docs/extending
	$(BIN)/mypy soft_shape_envs agents

format: $(STAMP)
	$(BIN)/ruff format soft_shape_envs agents tests examples docs/gen docs/extending
	$(BIN)/ruff check --fix soft_shape_envs agents tests examples docs/gen docs/extending

bench: $(STAMP)
	$(BIN)/softarm bench env

# the docs site, strict (a warning fails): site/index.html opens from disk, offline
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 OPENBLAS_NUM_THREADS=1 $(BIN)/mkdocs build --strict --quiet

clean:
	rm -rf $(VENV) .pytest_cache site
