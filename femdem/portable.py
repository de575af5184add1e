"""Whether numpy rounds as the C library does, so that a seed makes the same sample on every
machine.

numpy picks some of its loops by the CPU it finds. On a machine with AVX-512 its power, exp,
log, arctan2 (and a few more) come from vector code that rounds differently, in the last bit,
from the C library's functions that it calls elsewhere; a sample grown from a seed is chaotic,
so that last bit made another rock (the S = 2 paper scene's seed 0: 5,590 grains and a far
field of E = 293.6 MPa on an AVX-512 machine, 5,587 and 325.8 MPa elsewhere). The project's
venv starts every interpreter with those loops off (``NPY_DISABLE_CPU_FEATURES``, set by a
``.pth`` file that ``.ci/bootstrap.sh`` writes); ``numpy_rounds_as_libm`` tells whether they are.
"""

import math
import os

import numpy as np

# the dispatched targets of the pinned numpy whose loops round otherwise (numpy refuses, at
# import, a name that is not one of its targets)
NUMPY_TARGETS_OFF = "X86_V4 AVX512_ICL AVX512_SPR"


def numpy_rounds_as_libm():
    """True when numpy's power, exp, log and arctan2 give the C library's bits (math's) on a
    fixed set of arguments: the loops that depend on the CPU are off, or this CPU has none."""
    x = np.linspace(0.013, 9.7, 257)
    y = np.linspace(-3.1, 2.9, 257)
    pairs = (
        (x**3, [math.pow(a, 3) for a in x.tolist()]),
        (x ** (1 / 3), [math.pow(a, 1 / 3) for a in x.tolist()]),
        (np.exp(y), [math.exp(a) for a in y.tolist()]),
        (np.log(x), [math.log(a) for a in x.tolist()]),
        (np.arctan2(y, x), [math.atan2(b, a) for a, b in zip(x.tolist(), y.tolist())]),
    )
    return all(np.array_equal(got, np.array(want)) for got, want in pairs)


def portability_warning():
    """A sentence for the user when numpy's rounding depends on this CPU, else None."""
    if numpy_rounds_as_libm():
        return None
    return (
        "numpy's AVX-512 loops are on, so a seed makes another sample on this machine than on "
        "one without AVX-512 (the same statistics, other grains). For the same rock everywhere, "
        f"run femdem through the project's .venv/bin/python, or set "
        f'NPY_DISABLE_CPU_FEATURES="{NUMPY_TARGETS_OFF}" before Python starts'
        + (
            f" (it is {os.environ['NPY_DISABLE_CPU_FEATURES']!r} now)"
            if "NPY_DISABLE_CPU_FEATURES" in os.environ
            else ""
        )
        + "."
    )
