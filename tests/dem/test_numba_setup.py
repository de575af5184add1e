"""``femdem.configure``: Numba's threads and threading layer set by one explicit call;
importing femdem changes neither."""

import os
import subprocess
import sys

import numba
import pytest

import femdem
from femdem.errors import InputError


def fresh_python(code):
    """stdout of ``code`` run in a new interpreter with Numba's environment choice left out
    (a test must see what a user's script sees, not this process's settings)."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_THREADING_LAYER"}
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300
    )
    assert res.returncode == 0, res.stderr[-2000:]
    return res.stdout.strip()


def test_import_leaves_numba_alone_and_configure_sets_it():
    code = (
        "import numba; before = list(numba.config.THREADING_LAYER_PRIORITY); import femdem; "
        "assert numba.config.THREADING_LAYER_PRIORITY == before, 'import changed the layer'; "
        "s = femdem.configure(threads=1); assert numba.config.THREADING_LAYER_PRIORITY[0] == "
        "'omp'; assert s['threads'] == numba.get_num_threads() == 1; print('ok')"
    )
    assert fresh_python(code) == "ok"


def test_a_script_that_never_configures_gets_the_default_layer():
    """Numba's own first choice is TBB where its library is found; the first Simulation
    applies configure()'s defaults (OpenMP), as a case does."""
    code = (
        "import numba, numpy as np; from femdem.dem import LinearLaw, Particles, Simulation; "
        "s = Simulation(Particles(np.random.default_rng(0).random((40, 3)) * 0.01, 4e-4), "
        "LinearLaw(kn=1e3), dt=1e-5); s.run(3); print(numba.threading_layer())"
    )
    assert fresh_python(code) == "omp"


def test_configure_refuses_bad_values_by_name():
    with pytest.raises(InputError, match="'threads'"):
        femdem.configure(threads=0)
    with pytest.raises(InputError, match="'threading_layer'"):
        femdem.configure(threading_layer="gpu")
    n = numba.get_num_threads()
    assert femdem.configure(threads=n, threading_layer=None)["threads"] == n
