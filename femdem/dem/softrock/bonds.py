"""The bonds of a bonded scene, kept beside its Simulation: installation, the count per
grain, broken-bond events and the spin lock of grains left without a bond."""

import numpy as np
from numba import njit

from ...errors import InputError
from ..laws.base import LawState


@njit(cache=True)
def _entries(row_start, nbr, i, j):
    """List entry of each pair (i[q] < j[q]), -1 where the pair is not listed."""
    out = np.full(i.shape[0], -1, np.int64)
    for q in range(i.shape[0]):
        for k in range(row_start[i[q]], row_start[i[q] + 1]):
            if nbr[k] == j[q]:
                out[q] = k
                break
    return out


class BondBook(LawState):
    """The bonds of one Simulation under a ``BondDamageLaw``: ``count`` (intact bonds per
    particle, in the Simulation's particle order) and ``events`` (one tuple per broken bond:
    time (s), original ids i and j, contact point (m, 3 values), mode)."""

    def __init__(self, law, sim):
        super().__init__(law, sim)
        self.count = np.zeros(sim.p.n, np.int64)
        self.events = []

    def permuted(self, order):
        self.count = self.count[order]

    def install_bonds(self, pairs):
        sim, law = self.sim, self.law
        p = sim.p
        pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
        if pairs.size and (pairs.min() < 0 or pairs.max() >= p.n or np.any(pairs[:, 0] == pairs[:, 1])):
            raise InputError("Simulation.install_bonds: 'pairs' must hold two different particle ids in 0..n-1 per row.")
        ij = p.index_of(pairs)
        i, j = ij.min(axis=1), ij.max(axis=1)
        ks = _entries(sim.row_start, sim.nbr, i, j)
        far = np.flatnonzero(ks < 0)
        ks = np.unique(ks)   # a pair given twice is one bond
        if far.size:
            a, b = pairs[far[0]]
            raise InputError(f"Simulation.install_bonds: particles {a} and {b} ({far.size} pairs in all) are beyond "
                             f"the law's reach {sim.reach:.4g} m (g_b + 6 u_c): bond pairs no farther apart than g_b.")
        H_BOND, H_S = law.bond_slot, law.bond_state_slot
        sim.hist[:, H_BOND] = 0.0   # installing replaces any earlier bonds
        sim.hist[ks, H_BOND] = 1.0
        sim.hist[ks, H_S:] = 0.0
        sim.hist[ks, :3] = 0.0
        self.count[:] = 0
        rows = np.searchsorted(sim.row_start, ks, side="right") - 1
        np.add.at(self.count, rows, 1)
        np.add.at(self.count, sim.nbr[ks].astype(np.int64), 1)
        if law.lock_spins:
            sim.lock_spins(np.flatnonzero(self.count == 0))
        sim._restable()
        sim.reset_ledger()
        return int(ks.size)

    def intact_bonds(self):
        return int(self.count.sum() // 2)

    def bonded_pairs(self):
        sim = self.sim
        ks = np.flatnonzero(sim.hist[:, self.law.bond_slot] == 1.0)
        return np.c_[np.searchsorted(sim.row_start, ks, side="right") - 1, sim.nbr[ks]].astype(np.int64)

    def after_events(self, when):
        """Book the bonds the last step broke: an event each, the counts, the spin lock."""
        sim = self.sim
        ks = np.flatnonzero(sim.events)
        modes = sim.events[ks].copy()
        sim.events[ks] = 0
        i = np.searchsorted(sim.row_start, ks, side="right") - 1
        j = sim.nbr[ks].astype(np.int64)
        p = sim.p
        # position: the contact point on the line of centres (radius-weighted)
        x = (p.x[i] * p.r[j, None] + p.x[j] * p.r[i, None]) / (p.r[i] + p.r[j])[:, None]
        names = self.law.break_modes
        for a, b, xx, m in zip(p.ids[i], p.ids[j], x, modes):
            self.events.append((when, int(a), int(b), *xx, names[m - 1]))
        np.subtract.at(self.count, i, 1)
        np.subtract.at(self.count, j, 1)
        if self.law.lock_spins:
            both = np.r_[i, j]
            sim.lock_spins(np.unique(both[self.count[both] == 0]))

    def nbytes(self):
        return int(self.count.nbytes)
