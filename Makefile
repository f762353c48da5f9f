# Two commands do all set-up on a fresh clone: `make demo` and `make test`.
# Each creates .venv if it is missing, installs the project into it (again only when
# pyproject.toml changed), then runs the demo or the test suite.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.omnictrl-installed
BENCH_STAMP := $(VENV)/.omnictrl-bench-installed
OUT ?= out/demo

.PHONY: demo test bench clean

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test]"
	touch $(STAMP)

$(BENCH_STAMP): pyproject.toml $(STAMP)
	$(PY) -m pip install --quiet -e ".[test,bench]"
	touch $(BENCH_STAMP)

demo: $(STAMP)
	MPLBACKEND=Agg $(PY) -m omnictrl demo --out $(OUT)

test: $(STAMP)
	MPLBACKEND=Agg $(PY) -m pytest

bench: $(BENCH_STAMP)
	$(PY) benchmarks/run_all.py

clean:
	rm -rf $(VENV) out .pytest_cache benchmarks/out build *.egg-info
	rm -f jit_tmp* tmp_casadi_compiler_shell* *.so *.o
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
