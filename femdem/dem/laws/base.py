"""Shared pieces of the contact laws: the base class and small Numba helpers."""

import math
import weakref

import numpy as np
from numba import njit

from ...errors import InputError, check_known
from .. import kernels as K


def plain_pair_kernel(pair_force, parallel):
    """The shared pair kernel (``kernels.pair_forces``) of a law given by its ``pair_force``,
    with the contract's signature; threaded or serial, built once per process and law."""
    return K.pair_forces(pair_force, "threaded" if parallel else "serial_nrt_off")


class ContactLaw:
    """Base class; see ``femdem.dem.laws`` for the contract a law keeps."""

    name = "law"
    n_history = 0
    interaction_range = 0.0
    wall_material_keys = ()
    # the named per-chunk outputs its pair kernel fills (keys of kernels.OUTPUT_SLOTS)
    output_slots = ("strain", "dissipated_normal", "dissipated_tangential", "active")
    # whether its pair kernel flags pairs in ``events`` (one byte per listed pair) and counts
    # them in the "events" slot; the Simulation then hands them to ``attach``'s state
    pair_events = False
    # whether its kernel scales its lengths by the grains' Particles.length_scale
    reads_length_scale = False
    # the scene size (particles) from which the threaded kernels beat the serial ones: below
    # it a thread pool's start-up costs more than the pairs' work (the Simulation's default)
    parallel_min = 2000

    @property
    def history_flip(self):
        return np.ones(self.n_history)

    def pair_kernel(self, parallel=True):
        """The compiled pair kernel with the contract's signature (``femdem.dem.laws``)."""
        return plain_pair_kernel(self.pair_force, parallel)

    def attach(self, sim):
        """What this law keeps per Simulation beyond the per-pair history (a ``LawState``)."""
        return LawState(self, sim)

    def wall_params(self, material=None):
        """Parameters for a particle-wall pair; ``material`` is a dict of wall properties."""
        check_known(f"{self.name} wall material", (material or {}).keys(), self.wall_material_keys)
        return self.params.copy()

    def describe(self):
        return {"law": self.name}


class LawState:
    """The per-Simulation state of a law beyond its per-pair history, and what the law does
    between steps. The Simulation calls ``permuted(order)`` after reordering its particles
    (``order[new] = old``) and ``after_events(when)`` after a step whose pair kernel flagged
    pairs in ``sim.events`` (``when``: that step's start time, s). This default keeps nothing
    and has no bonds."""

    # one tuple per event: time (s), original ids i and j, contact point (m, 3 values), mode
    events = ()

    def __init__(self, law, sim):
        self.law = law
        # a weak reference: a strong one made every Simulation a reference cycle, whose arrays
        # stayed in memory after the last use until Python's cyclic collector happened to run
        self._sim = weakref.ref(sim)

    @property
    def sim(self):
        return self._sim()

    def link(self, sim):
        """Belong to ``sim`` (a Simulation unpickled from a checkpoint links its state again)."""
        self._sim = weakref.ref(sim)

    def __getstate__(self):
        state = dict(self.__dict__)
        state.pop("_sim")  # (the Simulation links it again when it is unpickled)
        return state

    def permuted(self, order):
        pass

    def after_events(self, when):
        pass

    def install_bonds(self, pairs):
        raise InputError(
            f"Simulation.install_bonds: the contact law '{self.law.name}' has no bonds; "
            "use femdem.dem.BondDamageLaw."
        )

    def intact_bonds(self):
        return 0

    def bonded_pairs(self):
        """The intact bonds as (k, 2) particle rows in the Simulation's current order."""
        return np.zeros((0, 2), np.int64)

    def broken_bonds(self):
        return event_table(self.events)

    def grain_fields(self):
        """Per-grain arrays of this state (owned rows) that travel with their grains between
        ranks, by name; ``take_grain_fields`` gets them back in the new rows (owned, then
        ghosts)."""
        return {}

    def take_grain_fields(self, fields):
        pass

    def nbytes(self):
        """Bytes this state holds in arrays."""
        return 0


def event_table(ev):
    """Events (tuples: time (s), original ids i and j, contact point (m, 3 values), mode) as a
    dict of arrays time, id_i, id_j, x ((k, 3)) and mode."""
    return {
        "time": np.array([e[0] for e in ev], float),
        "id_i": np.array([e[1] for e in ev], np.int64),
        "id_j": np.array([e[2] for e in ev], np.int64),
        "x": np.array([e[3:6] for e in ev], float).reshape(-1, 3),
        "mode": np.array([e[6] for e in ev], dtype=object),
    }


@njit(cache=True, inline="always")
def rotate_tangent(s0, s1, s2, n0, n1, n2):
    """Project a stored tangential vector onto the current tangent plane, keeping its length."""
    sn = s0 * n0 + s1 * n1 + s2 * n2
    old2 = s0 * s0 + s1 * s1 + s2 * s2
    r0 = s0 - sn * n0
    r1 = s1 - sn * n1
    r2 = s2 - sn * n2
    if old2 > 0.0:
        # the length is kept by |s| / |r| = (1 - eps)^(-1/2), eps = (s.n)^2 / |s|^2; a step turns
        # the plane by a tiny angle (eps ~ angle^2), where two terms of its series leave an
        # error below 4e-19 and save a root
        eps = sn * sn / old2
        if eps < 1e-6:
            sc = 1.0 + eps * (0.5 + 0.375 * eps)
            return r0 * sc, r1 * sc, r2 * sc
        new2 = r0 * r0 + r1 * r1 + r2 * r2
        if new2 > 0.0:
            sc = math.sqrt(old2 / new2)
            return r0 * sc, r1 * sc, r2 * sc
    return r0, r1, r2


@njit(cache=True, inline="always")
def tangential_spring(hist, k, kt, c_t, mu_fn, vt0, vt1, vt2, n0, n1, n2, dt):
    """Incremental tangential spring with a dashpot and a Coulomb cap on the total force.

    ``hist[k, 0:3]`` holds the spring force on j (N). Returns the total tangential force on j,
    the energy dissipated this step by slip and the dashpot and the energy the spring stores
    now, |t|^2 / 2 kt (J). The work uses the mean of the old and new spring forces, so a purely
    elastic step dissipates exactly nothing.
    """
    s0, s1, s2 = rotate_tangent(hist[k, 0], hist[k, 1], hist[k, 2], n0, n1, n2)
    du0 = vt0 * dt
    du1 = vt1 * dt
    du2 = vt2 * dt
    t0 = s0 - kt * du0
    t1 = s1 - kt * du1
    t2 = s2 - kt * du2
    f0 = t0 - c_t * vt0
    f1 = t1 - c_t * vt1
    f2 = t2 - c_t * vt2
    fmag2 = f0 * f0 + f1 * f1 + f2 * f2
    # a spring that sticks dissipates nothing: the energy it takes from the particles, -(s +
    # t)/2 . du, is the change of its stored energy (t.t - s.s) / 2 kt exactly, as t - s =
    # -kt du (the rotation keeps |s|); so only a slip needs the sum and its division
    d_spring = 0.0
    if fmag2 > mu_fn * mu_fn:
        sc = mu_fn / math.sqrt(fmag2) if fmag2 > 0.0 else 0.0
        f0 *= sc
        f1 *= sc
        f2 *= sc
        t0 = f0 + c_t * vt0
        t1 = f1 + c_t * vt1
        t2 = f2 + c_t * vt2
        if kt > 0.0:
            # energy taken by the spring (mean force), less the change of its stored energy
            taken = -0.5 * ((s0 + t0) * du0 + (s1 + t1) * du1 + (s2 + t2) * du2)
            d_spring = (
                taken - 0.5 * ((t0 * t0 + t1 * t1 + t2 * t2) - (s0 * s0 + s1 * s1 + s2 * s2)) / kt
            )
    hist[k, 0] = t0
    hist[k, 1] = t1
    hist[k, 2] = t2
    # Dashpot: the part of the total force beyond the spring, times the displacement.
    d_dash = -((f0 - t0) * du0 + (f1 - t1) * du1 + (f2 - t2) * du2)
    # (from the registers: read back from ``hist``, the stored energy cost a fifth of the
    # linear pair kernel's time)
    stored = 0.5 * (t0 * t0 + t1 * t1 + t2 * t2) / kt if kt > 0.0 else 0.0
    return f0, f1, f2, d_spring + d_dash, stored


def effective(a, b):
    """Harmonic combination a*b/(a+b), with b = inf meaning a."""
    if math.isinf(b):
        return a
    return a * b / (a + b)
