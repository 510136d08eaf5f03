# The README's two set-up commands: `make demo` and `make test`.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: install demo test lint bench libero-env clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip >/dev/null
	$(PY) -m pip install -e ".[dev]"
	# --no-deps: robosuite's mink pin and openpi-client's declared numpy<2 are not needed here
	# (openpi-client's one real need, dm-tree, is in the dev extra).
	$(PY) -m pip install --no-deps "robosuite==1.5.2" "openpi-client==0.1.2"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(PY) -m futureduet demo $(DEMO_ARGS)

test: $(STAMP)
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(PY) -m pytest -q $(TEST_ARGS)

lint: $(STAMP)
	$(PY) -m ruff check src tests

bench: $(STAMP)
	$(PY) -m futureduet bench latency --config tiny --out outputs/bench_latency.json

libero-env:
	bash scripts/make_libero_env.sh

clean:
	rm -rf $(VENV) .pytest_cache
