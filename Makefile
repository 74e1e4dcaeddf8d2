# maglev: every target sets up .venv itself on a fresh machine.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test test-fast bench clean setup cc fuzz browser keys

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	@# Byte-compile the installed packages once: with PYTHONDONTWRITEBYTECODE set (as on some CI
	@# machines) pip writes no .pyc and every run recompiles python-control, scipy and pydantic
	@# from source (2-4 s of each start-up; a misspelt spec then takes 1.2 s instead of 0.3 s).
	$(PY) -m compileall -q -j 0 $(VENV)/lib/python*/site-packages maglev_cli > /dev/null || true
	@# The mixed-mu kernels are compiled by numba on first use (about 45 s once; cached beside
	@# maglev_cli/mu/): here, so that a first design does not pause for it.
	$(PY) -c "from maglev_cli.mu.bounds import compile_kernels; print(f'compiled the mixed-mu kernels (numba) in {compile_kernels():.1f} s')"
	touch $(STAMP)

demo: $(STAMP)  ## design on the flexible-beam spec
	$(VENV)/bin/maglev design specs/beam.yaml

# The export tests compile the generated C code: install gcc (Debian package) where it is missing.
cc:  ## a C compiler for the export tests
	@command -v gcc >/dev/null 2>&1 || { \
	  SUDO=$$( [ "$$(id -u)" != 0 ] && command -v sudo >/dev/null 2>&1 && echo sudo ); \
	  $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq gcc libc6-dev; }

# The report test renders a report in headless Chromium (Debian package): install it where it is missing.
browser:  ## headless Chromium for the report test
	@command -v chromium >/dev/null 2>&1 || { \
	  SUDO=$$( [ "$$(id -u)" != 0 ] && command -v sudo >/dev/null 2>&1 && echo sudo ); \
	  $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq chromium; }

test: $(STAMP) cc browser  ## whole suite, paper reproductions included
	$(PY) -m pytest -q

test-fast: $(STAMP) cc browser  ## skip the slow paper reproductions
	$(PY) -m pytest -q -m "not slow"

keys: $(STAMP)  ## regenerate maglev_cli/spec/key_table.py after changing a spec model
	$(PY) -m maglev_cli.spec.key_table_build

fuzz: $(STAMP)  ## the spec fuzz suite with thousands of examples (make test runs 300)
	MAGLEV_FUZZ_EXAMPLES=$${MAGLEV_FUZZ_EXAMPLES:-5000} $(PY) -m pytest -q tests/test_fuzz_specs.py --hypothesis-show-statistics

bench: $(STAMP)  ## timings against python-control / dkpy on the same problems
	$(PY) -m pip install --quiet dkpy mpmath
	$(PY) bench/run.py

clean:
	rm -rf $(VENV) results/*/ .pytest_cache
