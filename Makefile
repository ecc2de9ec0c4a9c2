# Two entry points for a fresh machine (see README):
#   make sil    -> SIL crash run, results in out/sil
#   make test   -> the whole test suite (what .ci/run runs)
# and, to regenerate docs/RESULTS.md and docs/results/*.png from one run of the commands:
#   make results [RESULTS_ARGS='--with-bound --with-bench' | RESULTS_ARGS=--quick]
PY      ?= python3
VENV    ?= .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
RESULTS_ARGS ?=

.PHONY: sil test lint bench results clean

$(STAMP): pyproject.toml constraints.txt
	$(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -c constraints.txt -e '.[test]'
	touch $(STAMP)

sil: $(STAMP)
	$(VENV)/bin/activebelt sil --pulse ncap56 --bus auto --out out/sil

# in parallel, one worker per core, each test file on one worker (its module fixtures made once);
# the 20 slowest tests are printed at the end
test: $(STAMP)
	$(VPY) -m ruff check .
	$(VPY) -m pytest -q -n auto --dist loadfile --durations=20

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(VPY) $$b || exit 1; done

results: $(STAMP)
	$(VPY) benchmarks/results.py $(RESULTS_ARGS)

clean:
	rm -rf out build *.egg-info .pytest_cache
