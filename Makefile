# gridrt: `make test` runs the tests, `make hits` the Embree hit validation, `make tables` the paper's tables,
# `make report` the HTML page of the stored results. All set everything up themselves: a libLLVM Dr.Jit can
# drive and Chromium for the report's browser test (apt, when root) and a .venv with the pinned
# dependencies of requirements.lock.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
PROFILE ?= default

.PHONY: setup test hits tables report contact-sheet validate clean-venv
setup: $(VENV)/.installed

$(VENV)/.installed: requirements.lock pyproject.toml tools/ensure_llvm.sh tools/ensure_chromium.sh
	bash tools/ensure_llvm.sh
	bash tools/ensure_chromium.sh
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -r requirements.lock
	$(VENV)/bin/pip install --quiet --no-deps -e .
	touch $@

test: setup
	$(PY) -m pytest -q

hits: setup
	$(PY) -m harness hits

tables: setup
	$(PY) -m harness tables --profile $(PROFILE)

report: setup
	$(PY) -m harness report --profile $(PROFILE)

validate: setup
	$(PY) -m harness validate

contact-sheet: setup
	$(PY) -m harness.contact_sheet

clean-venv:
	rm -rf $(VENV)
