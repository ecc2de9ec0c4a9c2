# Two entry points for a fresh machine (see README):
#   make sil    -> SIL crash run, results in out/sil
#   make test   -> the whole test suite (what .ci/run runs)
PY      ?= python3
VENV    ?= .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed

.PHONY: sil test lint bench clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -e '.[test]'
	touch $(STAMP)

sil: $(STAMP)
	$(VENV)/bin/activebelt sil --pulse ncap56 --bus auto --out out/sil

test: $(STAMP)
	$(VPY) -m ruff check .
	$(VPY) -m pytest -q

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(VPY) $$b || exit 1; done

clean:
	rm -rf out build *.egg-info .pytest_cache
