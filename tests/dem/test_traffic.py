"""The memory-limit figures of bench_dem --floor: the triad kernel against numpy's, and the
streamed-bytes model against a count by hand on a settled box."""

import numpy as np

from femdem.dem import traffic
from femdem.reference import liggghts_box as box


def test_triad_kernel_equals_numpys():
    rng = np.random.default_rng(3)
    b, c = rng.random(1001), rng.random(1001)
    a = np.zeros(1001)
    traffic._triad(a, b, c, 2.5)
    assert np.array_equal(a, b + 2.5 * c)
    assert traffic.triad_bandwidth(1 << 12, repeats=2) > 0.0


def test_step_bytes_counts_the_lists_and_the_touching_pairs():
    sim = box.build(6, 5, threads=1, parallel=False)
    sim.run(3000)
    n, listed, touching = sim.p.n, sim.nbr.size, float(sim.touch.sum())
    assert touching > 0
    # per particle 14 vectors, 9 scalars, flags and two counts; per listed entry the int32
    # list and reverse index and three touch bytes; per touching pair 2 x (history + record)
    hand = (
        14 * 24
        + 9 * 8
        + 1
        + 4
        + 4
        + (listed * (4 + 3 + 4) + touching * 16 * (sim.hist.shape[1] + 6)) / n
    )
    assert np.isclose(traffic.step_bytes(sim), hand, rtol=1e-12)
