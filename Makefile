# mpmx: two commands on a fresh Debian 12 machine.
#   make demo   install what is missing, then run the tutorial's contact cube
#   make test   install what is missing, then run the whole test suite
# Other targets: make setup, make clean.

SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
APT_PACKAGES := python3-dolfinx python3-gmsh python3-meshio python3-matplotlib python3-numba python3-venv python3-dev libopenblas0-pthread gcc
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)

# mpirun as root (containers, CI) needs these; harmless otherwise
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1

.PHONY: setup apt venv demo test clean

setup: apt venv

apt:
	@missing=$$(for p in $(APT_PACKAGES); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q '^install ok installed' || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:" $$missing; \
	  $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq $$missing; \
	fi

# The venv sees Debian's dolfinx, petsc4py, mpi4py, numpy; constraints.txt stops pip replacing them.
venv: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml constraints.txt
	@[ -x $(PY) ] || /usr/bin/python3 -m venv --system-site-packages $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -c constraints.txt -e '.[test]'
	$(PY) -m mpmx.warmup
	@touch $@

demo: setup
	cd examples/contact_cube && ../../$(VENV)/bin/mpmx run input_data.json
	@echo; echo "cube_summary.csv:"; cat examples/contact_cube/output/cube_summary.csv

test: setup
	$(PY) -m pytest -q

clean:
	rm -rf examples/*/output examples/*/compare .pytest_cache
