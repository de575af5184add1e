"""How close a DEM step stands to the memory limit: one core's streaming bandwidth (a
STREAM-like triad) and the bytes a step moves per particle if every array its kernels touch
is streamed once (``cases/bench_dem.py --floor`` prints both)."""

import time

import numpy as np
from numba import njit

TRIAD_BYTES = 24  # per element of a = b + s c: two reads and one write of 8 bytes (STREAM's count)


@njit(cache=True)
def _triad(a, b, c, s):
    for i in range(a.shape[0]):
        a[i] = b[i] + s * c[i]


def triad_bandwidth(n=1 << 24, repeats=5):
    """One core's memory bandwidth (bytes/s): the best of ``repeats`` triads a = b + s c over
    three float64 arrays of ``n`` elements (the default, 128 MiB each, is far past any cache)."""
    a, b, c = np.zeros(n), np.ones(n), np.full(n, 2.0)
    _triad(a[:16], b[:16], c[:16], 3.0)  # (compiled before the clock starts)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        _triad(a, b, c, 3.0)
        best = min(best, time.perf_counter() - t0)
    return TRIAD_BYTES * n / best


def step_bytes(sim):
    """Bytes per particle a step of ``sim`` moves if each array its pair, wall and integration
    kernels touch is read once and each it writes is written once: a lower bound on its
    memory traffic (the gathers of the neighbours' positions and velocities, the caches'
    write-allocates and the wall arrays are not counted). Pair arrays count for the listed
    entries (list, touch flags, reverse index) and for the touching ones (history, records)."""
    p = sim.p
    n = max(p.n, 1)
    vec = 24  # one 3-vector of float64
    # flags, count, reverse row start; writes x, v, w
    per_particle = (
        3 * vec
        + 3 * 8
        + 8  # pair kernel reads x, v, w, r, inv_m, share, its row start
        + 2 * vec
        + 4  # and writes the row sums f, t and the contact count
        + 6 * vec
        + 4 * 8
        + 1
        + 4
        + 8  # integration reads x, v, w, f, t, f_ext, r, m, inv_m, inv_i,
        + 3 * vec
    )
    listed = sim.nbr.size
    touching = float(sim.touch.sum())
    rev = sim.rev_k.itemsize if sim.rev_k is not None else sim.nbr.itemsize
    # the list, the touch flags (read by both kernels,
    # written by the pair kernel), the reverse index
    per_listed = sim.nbr.itemsize + 3 * sim.touch.itemsize + rev
    width = sim.hist.shape[1] if sim.hist.ndim == 2 else 0
    # history read and written, records written and gathered
    per_touching = 2 * 8 * width + 2 * 8 * 6
    return per_particle + (per_listed * listed + per_touching * touching) / n
