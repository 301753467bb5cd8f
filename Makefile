# IKD: the two set-up commands are `make demo` and `make test`; both build .venv themselves.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-$(shell sha1sum requirements-dev.txt | cut -c1-12)

# Tier 1 (core) runs in a venv with numpy and pytest only: no bpy to import by accident.
CORE_VENV := .venv-core
CORE_PY := $(CORE_VENV)/bin/python
CORE_STAMP := $(CORE_VENV)/.installed-$(shell sha1sum requirements-core.txt | cut -c1-12)

# The Blender versions the suite runs on (`make test-matrix`), one venv each. `make test` has
# run the Blender tiers on the bpy of requirements-dev.txt already: `make test-matrix-rest` (CI)
# runs the other versions.
MATRIX_VERSIONS := 4.2.23 4.5.17 5.0.1 5.3.1
DEV_BPY := $(shell sed -n 's/^bpy==//p' requirements-dev.txt)
MATRIX_REST := $(filter-out $(DEV_BPY),$(MATRIX_VERSIONS))
MATRIX := .venv-matrix
MATRIX_HASH := $(shell sha1sum requirements-matrix.txt | cut -c1-12)
# bpy 5.3 is built for Python 3.13, the earlier wheels for Python 3.11.
matrix_python = $(if $(filter 5.3.%,$(1)),PYENV_VERSION=3.13.0 python3.13,$(PYTHON))
matrix_stamp = $(MATRIX)/$(1)/.installed-$(MATRIX_HASH)

# Both cores (pytest-xdist) for each tier; each test module stays on one worker, as its tests
# share module fixtures and Blender's one open file.
WORKERS ?= 2
XDIST = -n $(WORKERS) --dist loadfile

# $(call stage,NAME,COMMAND): run COMMAND and print its wall time, `stage NAME: 12.3 s`, to
# stderr (CI's log keeps them), failing or not.
stage = @start=$$(date +%s%N); $(2); status=$$?; \
	ms=$$(( ($$(date +%s%N) - start) / 1000000 )); \
	printf 'stage %s: %d.%d s\n' '$(1)' $$((ms / 1000)) $$((ms % 1000 / 100)) >&2; exit $$status

.PHONY: demo test test-core test-blender test-matrix test-matrix-rest bench build lint clean venv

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

define matrix_venv
$(call matrix_stamp,$(1)): requirements-matrix.txt
	test -x $(MATRIX)/$(1)/bin/python || $(call matrix_python,$(1)) -m venv $(MATRIX)/$(1)
	$(MATRIX)/$(1)/bin/python -m pip install --quiet --upgrade pip
	$(MATRIX)/$(1)/bin/python -m pip install --quiet -r requirements-matrix.txt bpy==$(1)
	rm -f $(MATRIX)/$(1)/.installed-*
	touch $$@
endef
$(foreach v,$(MATRIX_VERSIONS),$(eval $(call matrix_venv,$(v))))

venv: $(STAMP)

demo: $(STAMP)
	$(PY) scripts/demo.py --output out

# ruff, then tier 1 where bpy is not installed, then the Blender tiers (every other test) with
# bpy: the whole suite, each test once.
test: $(STAMP) $(CORE_STAMP)
	$(call stage,ruff,$(PY) -m ruff check . && $(PY) -m ruff format --check .)
	$(call stage,core,cd tests && ../$(CORE_PY) -m pytest -q -m core $(XDIST))
	$(call stage,blender,cd tests && ../$(PY) -m pytest -q -m "not core" $(XDIST))

test-core: $(CORE_STAMP)
	cd tests && ../$(CORE_PY) -m pytest -q -m core $(XDIST)

test-blender: $(STAMP)
	cd tests && ../$(PY) -m pytest -q -m "not core" $(XDIST)

# The Blender tiers on every version above, plus the core tier on 5.3 (numpy 2, Python 3.13;
# see scripts/run_matrix.py); one line `bpy <version>: N passed` each.
test-matrix: $(foreach v,$(MATRIX_VERSIONS),$(call matrix_stamp,$(v)))
	WORKERS=$(WORKERS) $(PYTHON) scripts/run_matrix.py $(MATRIX_VERSIONS)

test-matrix-rest: $(foreach v,$(MATRIX_REST),$(call matrix_stamp,$(v)))
	WORKERS=$(WORKERS) $(PYTHON) scripts/run_matrix.py $(MATRIX_REST)

bench: $(STAMP)
	$(PY) bench/run.py

build: $(STAMP)
	$(PY) scripts/build_extension.py --output-dir dist

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

clean:
	rm -rf out dist .pytest_cache tests/.pytest_cache
