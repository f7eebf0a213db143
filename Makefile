# Two entry points: `make demo` (closed-loop demo) and `make test` (the suite).
# Each creates .venv from pyproject.toml the first time it is needed.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench compare delay clean

$(STAMP): pyproject.toml
	@echo "make: installing redteleop and its dependencies into $(VENV), once (about 1 min)..."
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	@echo "make demo: redteleop run free-motion (two Pandas, 8 s simulated); the first run in a checkout"
	@echo "  compiles the control law with numba once (about 1.5 min on 2 free cores, up to 9 min on busy ones)"
	$(BIN)/redteleop run free-motion

# two pytest workers (pytest-xdist); the tests of the compiled step are one group
# (tests/conftest.py), so one worker compiles the kernels while the other runs the rest;
# mypy checks the package meanwhile (either failing fails the target)
test: $(STAMP)
	@$(BIN)/python -m mypy & mypy=$$!; \
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup; status=$$?; \
	wait $$mypy || exit 1; exit $$status

bench: $(STAMP)
	$(BIN)/python benchmarks/control_rate.py

compare: $(STAMP)
	$(BIN)/python benchmarks/compare.py

delay: $(STAMP)
	$(BIN)/python benchmarks/delay_study.py

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
