# FSI simulator: SMAC-SPH fluid (Numba) + dolfinx elastodynamics, coupled.
# `make setup` is idempotent: it installs only what is missing.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
DEBS := python3-dolfinx-real python3-numba python3-petsc4py python3-mpi4py python3-gmsh \
        python3-meshio python3-h5py python3-scipy python3-matplotlib python3-pytest python3-tqdm \
        python3-venv openmpi-bin
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1
export OMPI_MCA_rmaps_base_oversubscribe := 1

.PHONY: setup test run validate bench clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	@bash scripts/setup.sh
	@touch $@

test: setup
	$(PY) -m pytest -q tests

run: setup
	$(PY) -m workflows.sabo_dam --t-end 0.5 --output-dir results/sabo_dam

validate: setup
	bash scripts/validate.sh

bench: setup
	$(PY) -m workflows.bench --output-dir results/bench

clean:
	rm -rf results .pytest_cache
