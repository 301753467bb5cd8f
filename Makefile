# IKD: the two set-up commands are `make demo` and `make test`; both build .venv themselves.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-$(shell sha1sum requirements-dev.txt | cut -c1-12)

.PHONY: demo test test-core bench build lint clean

$(STAMP): requirements-dev.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements-dev.txt
	rm -f $(VENV)/.installed-*
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(PY) scripts/demo.py --output out

test: $(STAMP)
	$(PY) -m ruff check .
	cd tests && ../$(PY) -m pytest -q

test-core: $(STAMP)
	cd tests && ../$(PY) -m pytest -q -m "not blender"

bench: $(STAMP)
	$(PY) bench/run.py

build: $(STAMP)
	$(PY) scripts/build_extension.py --output-dir dist

lint: $(STAMP)
	$(PY) -m ruff check .

clean:
	rm -rf out dist .pytest_cache tests/.pytest_cache
