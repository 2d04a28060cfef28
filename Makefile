# kdpar: the two commands are `make demo` and `make test`; both set everything up first.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# Debian packages: OpenGL/X libraries that VTK (pyvista) loads; libegl1 + libgl1-mesa-dri
# (Mesa's software renderer) let `kdpar visualize` render off-screen with no display, Xvfb
# gives --interactive a virtual one; povray is the POV-Ray oracle's program (oracles/povray).
APT_PACKAGES := libgl1 libglu1-mesa libgl1-mesa-dri libxrender1 libxext6 libsm6 libegl1 xvfb povray
# The Blender oracle's own environment (bpy needs CPython 3.11 and numpy < 2)
BLENDER_VENV := .venv-blender
BLENDER_STAMP := $(BLENDER_VENV)/.installed
BLENDER_REQ := oracles/blender/requirements.txt

.PHONY: setup apt bytecode demo test test-all bench bench-quick lint clean

setup: apt $(STAMP) $(BLENDER_STAMP) bytecode

# kdpar's own bytecode, written here once (0.1 s when up to date): an editable install
# compiles none, and where PYTHONDONTWRITEBYTECODE is set (many container images) every
# kdpar process would compile its ~40 modules from source at start (0.14 s a command,
# measured on three_balls 64 x 64: the main process and the pool's fork server both)
bytecode: $(STAMP)
	@$(PY) -m compileall -q kdpar oracles

apt:
	@if [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null; then \
	  missing=""; for p in $(APT_PACKAGES) python3-venv; do \
	    dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	  done; \
	  if [ -n "$$missing" ]; then \
	    echo "apt-get install:$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
	  fi; \
	fi

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade "pip>=24"
	$(PY) -m pip install -q -e ".[dev]"
	@touch $(STAMP)

# without a Python 3.11 the script writes $(BLENDER_VENV)/UNAVAILABLE and no stamp
$(BLENDER_STAMP): $(BLENDER_REQ) oracles/blender/setup_env.sh
	@bash oracles/blender/setup_env.sh $(BLENDER_VENV) $(BLENDER_REQ)

demo: setup
	$(VENV)/bin/kdpar render configs/quickstart.yaml -o out/demo --force

# the suite, then the `nojit` subset again with numba's JIT off (kernels as plain Python)
test: setup
	$(PY) -m pytest -q
	NUMBA_DISABLE_JIT=1 $(PY) -m pytest -q -m nojit -p no:cacheprovider

test-all: setup
	$(PY) -m pytest -q -m "slow or not slow"

bench: setup
	@for b in benchmarks/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

# a smoke run of the paper comparisons (toy sizes, 2 seeds; docs/RESULTS.md says QUICK)
bench-quick: setup
	$(PY) benchmarks/results.py --quick

lint: setup
	$(VENV)/bin/ruff check kdpar oracles tests benchmarks

clean:
	rm -rf $(VENV) $(BLENDER_VENV) out .pytest_cache
