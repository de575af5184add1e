# The two commands a newcomer needs: `make demo` and `make test`. Each sets itself up.
PY     := .venv/bin/python
MPIRUN := .venv/bin/mpirun
# pytest exits 5 when it collected nothing: that is a failure here, as is any other non-zero code.
PYTEST := $(PY) -m pytest -p no:cacheprovider

.PHONY: venv demo test test-serial test-mpi bench clean

venv:
	@bash .ci/bootstrap.sh

demo: venv
	$(MPIRUN) -n 1 $(PY) cases/demo_box.py

# one temporary cache (FEMDEM_CACHE: samples, calibrations, meshes) for both suites, so the MPI
# suite reuses what the serial one made and neither writes into the checkout's results/
test: venv
	@cache="$${FEMDEM_CACHE:-$$(mktemp -d)}"; \
	FEMDEM_CACHE="$$cache" $(MAKE) --no-print-directory test-serial && \
	FEMDEM_CACHE="$$cache" $(MAKE) --no-print-directory test-mpi; rc=$$?; \
	[ -n "$$FEMDEM_CACHE" ] || rm -rf "$$cache"; exit $$rc

test-serial:
	$(PY) -m ruff check femdem cases tests meshes
	$(PY) -m ruff format --check --quiet femdem cases tests meshes
	$(PYTEST) -q -m "not mpi" tests

test-mpi:
	$(MPIRUN) -n 2 $(PY) -m pytest -p no:cacheprovider -q -m mpi tests/mpi

bench: venv
	$(PY) cases/bench_dem.py

clean:
	rm -rf results .pytest_cache
