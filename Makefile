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

# Until the service lands this renders a frame and a contact sheet of the simulated eye into out/.
run: venv
	mkdir -p out
	$(BIN)/retinav render --eye-seed 1 --episode-seed 0 --tip-height-mm 1.0 --out out/frame.png
	$(BIN)/retinav render --eye-seed 1 --sheet --out out/sheet.png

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
