"""``femdem.configure``: Numba's threads and threading layer set by one explicit call;
importing femdem changes neither."""

import subprocess
import sys

import numba
import pytest

import femdem
from femdem.errors import InputError


def test_import_leaves_numba_alone_and_configure_sets_it():
    code = ("import numba; before = list(numba.config.THREADING_LAYER_PRIORITY); import femdem; "
            "assert numba.config.THREADING_LAYER_PRIORITY == before, 'import changed the layer'; "
            "s = femdem.configure(threads=1); assert numba.config.THREADING_LAYER_PRIORITY[0] == 'omp'; "
            "assert s['threads'] == numba.get_num_threads() == 1; print('ok')")
    env = {k: v for k, v in __import__("os").environ.items() if k != "NUMBA_THREADING_LAYER"}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr[-2000:]


def test_configure_refuses_bad_values_by_name():
    with pytest.raises(InputError, match="'threads'"):
        femdem.configure(threads=0)
    with pytest.raises(InputError, match="'threading_layer'"):
        femdem.configure(threading_layer="gpu")
    n = numba.get_num_threads()
    assert femdem.configure(threads=n, threading_layer=None)["threads"] == n
