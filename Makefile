# Two commands do all set-up on a fresh clone: `make demo` and `make test`.
# Each creates .venv if it is missing, installs the project into it (again only when
# pyproject.toml changed), then runs the demo or the test suite.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.omnictrl-installed
BENCH_STAMP := $(VENV)/.omnictrl-bench-installed
OUT ?= out/demo

.PHONY: demo test bench docs clean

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
	$(PY) -m ruff check omnictrl tests benchmarks examples docs tools
	MPLBACKEND=Agg $(PY) -m pytest -m "not serial" -n auto --maxprocesses 4 --dist loadgroup
	MPLBACKEND=Agg $(PY) -m pytest -m serial

bench: $(BENCH_STAMP)
	$(PY) benchmarks/run_all.py

# API reference and user guide: out/docs/html/index.html. Warnings are errors; -E rereads
# every page, because autodoc does not notice edited docstrings.
docs: $(STAMP)
	MPLBACKEND=Agg $(PY) -m sphinx -b html -E -W --keep-going -q -d out/docs/doctrees docs out/docs/html

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache benchmarks/out build *.egg-info
	rm -f jit_tmp* tmp_casadi_compiler_shell* *.so *.o
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
