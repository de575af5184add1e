"""The Verlet list against a brute-force O(N^2) search, and contact history across rebuilds."""

import numpy as np
import pytest
from scenes import gas_in_box, random_packing

from femdem.dem import LinearLaw
from femdem.dem.neighbours import build_list


def brute_pairs(x, r, extra):
    d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1)
    cut = r[:, None] + r[None, :] + extra
    i, j = np.nonzero(np.triu(d < cut, k=1))
    return set(zip(i.tolist(), j.tolist()))


def listed_pairs(row_start, nbr):
    out = set()
    for i in range(len(row_start) - 1):
        for k in range(row_start[i], row_start[i + 1]):
            out.add((i, int(nbr[k])))
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("ratio", [1.0, 2.0, 5.0])
def test_list_equals_brute_force(seed, ratio):
    x, r = random_packing(600, ratio, box=25.0, seed=seed)
    extra = 0.3
    row_start, nbr, rev_start, rev_k = build_list(x, r, extra)
    pairs = listed_pairs(row_start, nbr)
    assert len(pairs) == len(nbr)  # no duplicates
    assert pairs == brute_pairs(x, r, extra)
    for i in range(len(r)):  # rows sorted, reverse list consistent
        row = nbr[row_start[i] : row_start[i + 1]]
        assert np.all(np.diff(row) > 0)
        assert np.all(nbr[rev_k[rev_start[i] : rev_start[i + 1]]] == i)


def test_flat_and_elongated_domains():
    rng = np.random.default_rng(5)
    x = np.c_[rng.uniform(0, 200, 400), rng.uniform(0, 3, 400), rng.uniform(0, 0.5, 400)]
    r = rng.uniform(0.2, 1.0, 400)
    row_start, nbr, _, _ = build_list(x, r, 0.1)
    assert listed_pairs(row_start, nbr) == brute_pairs(x, r, 0.1)


def test_touching_pairs_match_brute_force_while_moving():
    """Particles fly across cells and far past the skin: the list always holds every touching
    pair."""
    sim = gas_in_box(n_side=5, speed=2.0, seed=3, dt=2e-6, skin=5e-5, reorder_every=2)
    x0 = sim.p.x.copy()
    for step in range(1500):
        sim.step()
        if step % 50 == 0:
            p = sim.p
            brute = brute_pairs(p.x, p.r, 0.0)
            # the list at this moment must contain every touching pair
            assert brute <= {
                (min(a, b), max(a, b)) for a, b in listed_pairs(sim.row_start, sim.nbr)
            }
    moved = np.linalg.norm(sim.p.x[np.argsort(sim.p.ids)] - x0, axis=1)
    assert moved.max() > 20 * sim.skin and sim.rebuilds > 10


def test_history_survives_rebuild_and_reorder():
    # friction, so that tangential springs build up
    sim = gas_in_box(n_side=5, speed=0.3, seed=4, dt=2e-6, law=LinearLaw(kn=1e3, mu=0.5))
    for _ in range(3000):
        sim.step()
    ids = sim.p.ids

    def history_by_ids():
        out = {}
        for i in range(sim.p.n):
            for k in range(sim.row_start[i], sim.row_start[i + 1]):
                if sim.touch[k]:
                    a, b = ids[i], ids[sim.nbr[k]]
                    h = sim.hist[k].copy()
                    out[(a, b) if a < b else (b, a)] = h if a < b else -h
        return out

    before = history_by_ids()
    assert any(np.abs(h).sum() > 0 for h in before.values())
    sim.rebuild_list(reorder=True)
    ids = sim.p.ids
    after = history_by_ids()
    assert before.keys() == after.keys()
    for key in before:
        assert np.array_equal(before[key], after[key])
