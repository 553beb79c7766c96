# MobileBody: two commands do all the set-up (see README.md).
#   make report   create .venv, install, run the validation on the bundled data -> reports/
#   make test     create/update .venv, run the whole test suite (tests and notebooks)

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: test report bench clean venv

venv: $(STAMP)

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "MobileBody needs Python >= 3.11, found " + sys.version.split()[0]'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# one worker per core; a file's tests stay on one worker, so a module's fixture (the validation run) runs once
test: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest -n auto --dist loadfile

report: $(STAMP)
	MPLBACKEND=Agg $(BIN)/mobilebody validate --out reports --jobs 2

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

clean:
	rm -rf $(VENV) .pytest_cache reports/*.pdf reports/*.png reports/summary.json
