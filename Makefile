# IKD: the two set-up commands are `make demo` and `make test`; both build .venv themselves.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-$(shell sha1sum requirements-dev.txt | cut -c1-12)

# Tier 1 (core) runs in a venv with numpy and pytest only: no bpy to import by accident.
CORE_VENV := .venv-core
CORE_PY := $(CORE_VENV)/bin/python
CORE_STAMP := $(CORE_VENV)/.installed-$(shell sha1sum requirements-core.txt | cut -c1-12)

.PHONY: demo test test-core bench build lint clean venv

$(STAMP): requirements-dev.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements-dev.txt
	rm -f $(VENV)/.installed-*
	touch $(STAMP)

$(CORE_STAMP): requirements-core.txt
	test -x $(CORE_PY) || $(PYTHON) -m venv $(CORE_VENV)
	$(CORE_PY) -m pip install --quiet --upgrade pip
	$(CORE_PY) -m pip install --quiet -r requirements-core.txt
	rm -f $(CORE_VENV)/.installed-*
	touch $(CORE_STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(PY) scripts/demo.py --output out

# ruff, then tier 1 where bpy is not installed, then the whole suite with bpy.
test: $(STAMP) $(CORE_STAMP)
	$(PY) -m ruff check .
	cd tests && ../$(CORE_PY) -m pytest -q -m core
	cd tests && ../$(PY) -m pytest -q

test-core: $(CORE_STAMP)
	cd tests && ../$(CORE_PY) -m pytest -q -m core

bench: $(STAMP)
	$(PY) bench/run.py

build: $(STAMP)
	$(PY) scripts/build_extension.py --output-dir dist

lint: $(STAMP)
	$(PY) -m ruff check .

clean:
	rm -rf out dist .pytest_cache tests/.pytest_cache
