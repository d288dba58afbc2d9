# Two set-up commands: `make run` and `make test` (see README).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl

.PHONY: run test venv lint typecheck pytest clean

$(BIN)/retinav: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --disable-pip-version-check -q -e '.[dev]'
	touch $@

venv: $(BIN)/retinav

# The service: simulator, API, page and 3-D view on loopback; it prints the page's URL with the control token.
# RETINAV_* environment variables (see README) configure it, e.g. RETINAV_PERCEPTION=oracle make run.
# Serves the shipped GoalNet; without models/goalnet.pt it serves ground-truth (oracle) perception and says so.
run: venv
	@test -f models/goalnet.pt || echo "NOTE: models/goalnet.pt is missing: serving with ground-truth (oracle) perception"
	$(BIN)/retinav serve $$(test -f models/goalnet.pt || echo --perception oracle)

lint: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: venv
	$(BIN)/mypy sim planning models autonomy server benchmarks

pytest: venv
	$(BIN)/pytest -q

test: lint typecheck pytest

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
