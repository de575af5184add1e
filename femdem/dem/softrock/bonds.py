"""The bonds of a bonded scene, kept beside its Simulation: installation, the count per
grain, broken-bond events and the spin lock of grains left without a bond."""

import numpy as np
from numba import njit

from ...errors import InputError
from ..laws.base import LawState, event_table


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
    particle, in the Simulation's particle order; on a distributed scene the owned rows hold
    their grain's count over all ranks, ghost rows are not kept) and ``events`` (one tuple per
    broken bond: time (s), original ids i and j, contact point (m, 3 values), mode; on a
    distributed scene the bonds this rank computed)."""

    def __init__(self, law, sim):
        super().__init__(law, sim)
        self.count = np.zeros(sim.p.n, np.int64)
        self.events = []

    def permuted(self, order):
        self.count = self.count[order]

    def grain_fields(self):  # (a grain's count moves with it between ranks)
        return {"bond_count": self.count[: self.sim.domain.owned_rows()]}

    def take_grain_fields(self, fields):
        self.count = np.ascontiguousarray(fields["bond_count"], np.int64)

    def install_bonds(self, pairs):
        sim, law = self.sim, self.law
        p, n = sim.p, sim.domain.owned_rows()
        pairs = np.asarray(sim.domain.from_root(pairs), np.int64).reshape(-1, 2)
        if pairs.size and (
            pairs.min() < 0
            or pairs.max() >= sim.domain.scene_size()
            or np.any(pairs[:, 0] == pairs[:, 1])
        ):
            raise InputError(
                "Simulation.install_bonds: 'pairs' must hold two different particle ids in 0..n-1 "
                "per row."
            )
        ij = sim.domain.rows_of_ids(pairs)
        i, j = ij.min(axis=1), ij.max(axis=1)
        # listed here: both grains here and the first owned (a ghost comes after the owned rows)
        here = np.flatnonzero((i >= 0) & (i < n))
        ks = np.full(len(pairs), -1, np.int64)
        ks[here] = _entries(sim.row_start, sim.nbr, i[here], j[here])
        far = np.flatnonzero(sim.domain.sum((ks >= 0).astype(np.int64)) == 0)  # listed on no rank
        ks = np.unique(ks[ks >= 0])  # a pair given twice is one bond
        if far.size:
            a, b = pairs[far[0]]
            raise InputError(
                f"Simulation.install_bonds: particles {a} and {b} ({far.size} pairs in all) are "
                "beyond "
                f"the law's reach {sim.reach:.4g} m (g_b + 6 u_c; in a graded sample that times "
                "the pair's scale): bond pairs no farther apart than g_b."
            )
        sim.hist[:, law.bond_slot] = 0.0  # installing replaces any earlier bonds
        sim.hist[ks] = 0.0
        sim.hist[ks, law.bond_slot] = 1.0
        rows = np.searchsorted(sim.row_start, ks, side="right") - 1
        count = np.zeros(p.n, np.int64)
        np.add.at(count, rows, 1)
        np.add.at(count, sim.nbr[ks].astype(np.int64), 1)
        self.count = np.zeros(p.n, np.int64)
        self.count[:n] = sim.domain.to_owners(count)
        if law.lock_spins:
            sim.lock_spins(np.flatnonzero(self.count[:n] == 0))
        sim.refresh_stable_step()
        sim.reset_ledger()
        return int(sim.domain.sum(ks.size))

    def intact_bonds(self):
        sim = self.sim
        return int(sim.domain.sum(int(self.count[: sim.domain.owned_rows()].sum()))) // 2

    def bonded_pairs(self):
        sim = self.sim
        ks = np.flatnonzero(sim.hist[:, self.law.bond_slot] == 1.0)
        return np.c_[np.searchsorted(sim.row_start, ks, side="right") - 1, sim.nbr[ks]].astype(
            np.int64
        )

    def broken_bonds(self):
        return event_table(self.sim.domain.gather_events(self.events))

    def after_events(self, when):
        """Book the bonds the last step broke: an event each, the counts, the spin lock
        (collective on a distributed scene)."""
        sim = self.sim
        ks = np.flatnonzero(sim.events)
        modes = sim.events[ks].copy()
        sim.events[ks] = 0
        i = np.searchsorted(sim.row_start, ks, side="right") - 1
        j = sim.nbr[ks].astype(np.int64)
        p, n = sim.p, sim.domain.owned_rows()
        # position: the contact point on the line of centres (radius-weighted)
        x = (p.x[i] * p.r[j, None] + p.x[j] * p.r[i, None]) / (p.r[i] + p.r[j])[:, None]
        names = self.law.break_modes
        for a, b, xx, m in zip(p.ids[i], p.ids[j], x, modes):
            self.events.append((when, int(a), int(b), *xx, names[m - 1]))
        lost = np.zeros(p.n, np.int64)
        np.add.at(lost, i, 1)
        np.add.at(lost, j, 1)
        lost = sim.domain.to_owners(lost)
        self.count[:n] -= lost
        if self.law.lock_spins:
            sim.lock_spins(np.flatnonzero((lost > 0) & (self.count[:n] == 0)))

    def nbytes(self):
        return int(self.count.nbytes)
