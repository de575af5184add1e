"""The DEM's spatial decomposition on any number of ranks (``make test`` runs it on two;
``tests/dem/test_domain_ranks.py`` on three): grains and pair histories are never lost or
duplicated when they migrate, and the ghost shell holds exactly the grains within its width
above the cut and hands values back to their owners."""

import numpy as np
import pytest
from mpi4py import MPI

from femdem.dem.slabs import Halo, Slabs, migrate, pair_keys
from femdem.errors import InputError

comm = MPI.COMM_WORLD


def _scene(n=600, seed=4):
    """The same grains on every rank (ids, positions, a per-grain value); rank 0 starts with all."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 1.0, (n, 3)) * [1.0, 0.3, 0.3]
    return np.arange(n, dtype=np.int64), x, rng.normal(size=(n, 2))


def _checksum(ids, fields):
    """Global count and sums that change if any grain is lost, duplicated or mixed with another."""
    local = np.array([ids.size, ids.sum(), (ids * fields["q"][:, 0]).sum(), fields["x"].sum()])
    return comm.allreduce(local)


def test_grains_and_pairs_survive_migration_every_step():
    ids0, x0, q0 = _scene()
    mine = slice(None) if comm.rank == 0 else slice(0, 0)
    ids, fields = ids0[mine], {"x": x0[mine].copy(), "q": q0[mine].copy()}
    # pair histories of every pair closer than 0.08, value = a function of the two ids
    d = np.linalg.norm(x0[:, None] - x0[None], axis=2)
    i, j = np.nonzero(np.triu(d < 0.08, 1))
    keys0 = pair_keys(ids0, i, j)
    vals0 = np.c_[keys0[:, 0] * 1000.0 + keys0[:, 1], -keys0[:, 1]]
    keys, vals = (keys0, vals0) if comm.rank == 0 else (keys0[:0], vals0[:0])
    rng = np.random.default_rng(100 + comm.rank)
    slabs = Slabs.balanced(comm, fields["x"], axis=0)
    assert slabs.axis == 0
    start = _checksum(ids, fields)
    for step in range(60):
        before = _checksum(ids, fields)
        table = np.empty((ids0.size, 5))
        table[np.concatenate(comm.allgather(ids))] = np.concatenate(
            comm.allgather(np.c_[fields["x"], fields["q"]])
        )
        ids, fields, keys, vals = migrate(slabs, ids, fields, keys, vals)
        # every grain is on the rank that owns it, once, with its own values
        assert np.all(slabs.owner(fields["x"]) == comm.rank)
        every = np.concatenate(comm.allgather(ids))
        assert np.array_equal(np.sort(every), ids0), f"step {step}: grains lost or duplicated"
        assert np.array_equal(np.c_[fields["x"], fields["q"]], table[ids])
        after = _checksum(ids, fields)
        # counts and id sums exactly; sums of values up to the order they are added in
        assert np.array_equal(after[:2], start[:2]) and np.isclose(
            after[2], start[2], rtol=1e-12, atol=0
        )
        assert np.allclose(after, before, rtol=1e-12, atol=0)
        # a pair is on the lower of its grains' ranks, with its own values, and nowhere else
        owner = dict(
            zip(
                every.tolist(),
                np.concatenate(comm.allgather(np.full(ids.size, comm.rank))).tolist(),
            )
        )
        assert np.array_equal(vals[:, 0], keys[:, 0] * 1000.0 + keys[:, 1]) and np.array_equal(
            vals[:, 1], -keys[:, 1]
        )
        want = {tuple(k) for k in keys0.tolist() if comm.rank == min(owner[k[0]], owner[k[1]])}
        assert {tuple(k) for k in keys.tolist()} == want and len(want) == len(keys)
        assert sum(comm.allgather(len(keys))) == len(keys0)
        # grains wander across the cuts (a tenth of the box per step)
        a = np.abs(fields["x"][:, 0] + rng.normal(0, 0.1, ids.size))
        fields["x"][:, 0] = np.where(a > 1.0, 2.0 - a, a)  # reflected at the ends of the box
        if step % 20 == 19:  # rebalance by count now and then
            slabs = Slabs.balanced(comm, fields["x"], axis=0)
            counts = np.bincount(
                np.concatenate(comm.allgather(slabs.owner(fields["x"]))), minlength=comm.size
            )
            assert counts.max() - counts.min() <= 1


def test_the_halo_holds_the_grains_within_its_width():
    ids0, x0, q0 = _scene(n=400, seed=7)
    slabs = Slabs.balanced(comm, x0 if comm.rank == 0 else x0[:0], axis=None)
    assert slabs.axis == 0  # the longest side
    ids, f, _, _ = migrate(
        slabs,
        ids0 if comm.rank == 0 else ids0[:0],
        {"x": x0 if comm.rank == 0 else x0[:0], "q": q0 if comm.rank == 0 else q0[:0]},
    )
    width = 0.05
    halo = Halo(slabs, f["x"], width)
    ghost_ids = halo.forward(ids)
    assert np.array_equal(halo.forward(f["x"]), x0[ghost_ids]) and ghost_ids.size == halo.n_ghosts
    k, c = comm.rank, slabs.cuts
    a = x0[:, 0]
    above = (a >= c[k + 1]) & (a < c[k + 1] + width)  # the upper rank's grains near the shared cut
    assert np.array_equal(np.sort(ghost_ids), np.flatnonzero(above))
    # values handed back to the owners: each ghost's id times ten
    back = halo.back(10 * ghost_ids)
    assert np.array_equal(back, 10 * ids[halo.sent])
    messages, nbytes = halo.message_sizes(56)
    assert (messages, nbytes) == ((1, 56 * halo.sent.size) if k > 0 else (0, 0))
    assert comm.allreduce(halo.n_ghosts) == comm.allreduce(halo.sent.size)


def test_slabs_thinner_than_the_ghost_width_are_refused_by_name():
    slabs = Slabs(comm, [-np.inf] + [0.1 * k for k in range(1, comm.size)] + [np.inf], axis=0)
    if comm.size < 3:
        slabs.check(1.0)  # no inner slab: nothing to refuse
        return
    with pytest.raises(InputError, match="thinner than the ghost width"):
        slabs.check(0.5)
