"""numpy rounds as the C library does in the project's venv, on any CPU: the venv's start-up
line turns numpy's CPU-picked loops off, so a seed makes the same sample on every machine."""

import os
import subprocess
import sys

from femdem.portable import NUMPY_TARGETS_OFF, numpy_rounds_as_libm, portability_warning


def python(code, env):
    """What a fresh interpreter of this venv prints running ``code`` under ``env``, by line."""
    return subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout.splitlines()


def test_numpy_rounds_as_the_c_library_here():
    assert numpy_rounds_as_libm()
    assert portability_warning() is None


def test_a_fresh_interpreter_of_the_venv_starts_with_the_loops_off():
    env = {k: v for k, v in os.environ.items() if k != "NPY_DISABLE_CPU_FEATURES"}
    out = python(
        "import os; from femdem.portable import numpy_rounds_as_libm as f; "
        "print(os.environ.get('NPY_DISABLE_CPU_FEATURES')); print(f())",
        env,
    )
    assert out == [NUMPY_TARGETS_OFF, "True"]


def test_the_warning_names_the_fix_when_the_loops_are_on():
    """With the loops forced on (an empty NPY_DISABLE_CPU_FEATURES), a machine with AVX-512
    rounds otherwise and is told how to mend it; one without rounds as libm either way."""
    out = python(
        "import numpy as np; from femdem.portable import portability_warning as w; "
        "f = np._core._multiarray_umath.__cpu_features__; "
        "print(bool(f.get('X86_V4'))); print(w())",
        {**os.environ, "NPY_DISABLE_CPU_FEATURES": ""},
    )
    if out[0] == "True":
        assert "NPY_DISABLE_CPU_FEATURES" in out[1] and NUMPY_TARGETS_OFF in out[1]
    else:
        assert out[1] == "None"
