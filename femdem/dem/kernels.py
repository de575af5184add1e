"""The per-step Numba kernels of the DEM: pair forces, wall forces and integration.

Race-free by construction: a pair kernel sums each particle's own side of the pairs in its
row (it owns i) and writes the other side per list entry; wall forces per particle (each
chunk works through its own particles of each wall's list); each particle then gathers the
entries where it is j (through the reverse list) and its wall force; sums over particles
(wall reactions, energies) go to per-chunk buffers that are added up afterwards.
"""

import math

import numpy as np
from numba import njit, prange

from .binding import bind, unbound
from .particles import DRIVEN, FIXED, SPIN_LOCKED
from .walls import (
    CYLINDER,
    GAP,
    N_REACT,
    PLANE,
    cylinder_contact,
    plane_contact,
    wall_contact_function,
)

# The kernels that call a law's function are templates: ``pair_forces(law.pair_force)`` and the
# like give their compiled copies with the law's function bound (``binding.bind``: cached on
# disk, one copy per law and kind). ``pair_force``, ``pair_stiffness``, ``wall_contact`` (the
# walls' dispatcher, ``walls.wall_contact_function``): the names they bind.
pair_force = pair_stiffness = wall_contact = unbound


# Per-chunk energy slots after the wall reactions.
# MAX_SPEED2: the largest squared speed a particle moved at in the step (m^2/s^2; inf if NaN).
(
    E_KIN_T,
    E_KIN_R,
    W_GRAV,
    D_DAMP,
    E_WALL,
    D_WALL_N,
    D_WALL_T,
    W_WALL,
    W_DRIVEN,
    W_EXT,
    MAX_SPEED2,
    N_E,
) = range(12)
# Per-chunk output slots of a pair kernel: strain energy, normal and tangential contact
# dissipation, active pairs (every law); bond dissipation, pairs flagged in ``events`` this
# step (bonds that broke), intact bonds, return mappings that fell back and the energy of
# forces handed over at a break (a law that declares them in ``output_slots``). The
# stepper's ledger reads all of them; a law leaves the ones it does not declare zero.
(
    O_STRAIN,
    O_DN,
    O_DT,
    O_ACTIVE,
    O_BOND_DISS,
    O_EVENTS,
    O_INTACT,
    O_UNCONVERGED,
    O_HANDOVER,
    N_OUT,
) = range(10)
OUTPUT_SLOTS = {
    "strain": O_STRAIN,
    "dissipated_normal": O_DN,
    "dissipated_tangential": O_DT,
    "active": O_ACTIVE,
    "dissipated_bond": O_BOND_DISS,
    "events": O_EVENTS,
    "intact_bonds": O_INTACT,
    "unconverged": O_UNCONVERGED,
    "handover": O_HANDOVER,
}
# Pair-force record per list entry: force on j (3), torque on j (3) (a bonded law adds a
# pair moment, so j's torque is not a multiple of i's). The force and torque on i go into
# i's row sums instead.
N_CF = 6


@njit(cache=True, inline="always")
def contact_kinematics(v, w, i, j, ri, rj, d0, d1, d2, dd):
    """Of a pair i, j at centre offset d = x_j - x_i (|d|^2 = dd): the unit normal n (i to
    j), the overlap (m), the lever arms a_i, a_j from the centres to the contact point, and
    the velocity of j's contact point relative to i's, v_j + w_j x (-a_j n) - v_i - w_i x (a_i n),
    with its normal part vn (m/s, positive when separating)."""
    d = math.sqrt(dd)
    inv_d = 1.0 / d
    n0 = d0 * inv_d
    n1 = d1 * inv_d
    n2 = d2 * inv_d
    delta = ri + rj - d
    ai = ri - 0.5 * delta
    aj = rj - 0.5 * delta
    wa0 = aj * w[j, 0] + ai * w[i, 0]
    wa1 = aj * w[j, 1] + ai * w[i, 1]
    wa2 = aj * w[j, 2] + ai * w[i, 2]
    vr0 = v[j, 0] - v[i, 0] - (wa1 * n2 - wa2 * n1)
    vr1 = v[j, 1] - v[i, 1] - (wa2 * n0 - wa0 * n2)
    vr2 = v[j, 2] - v[i, 2] - (wa0 * n1 - wa1 * n0)
    return n0, n1, n2, delta, ai, aj, vr0, vr1, vr2, vr0 * n0 + vr1 * n1 + vr2 * n2


@njit(cache=True, inline="always")
def write_pair_record(
    cf, k, sc, fn, f0, f1, f2, n0, n1, n2, ai, aj, M0, M1, M2, F0i, F1i, F2i, T0i, T1i, T2i
):
    """Write list entry k's record: the force on j, F = sc (fn n + f) (N), and the torque on
    j, (-aj n) x F - sc M (N m); M is a pair moment on i. Returns i's running row sums
    (force F0i.., torque T0i..) with this pair's side added: -F and (ai n) x (-F) + sc M."""
    F0 = sc * (fn * n0 + f0)
    F1 = sc * (fn * n1 + f1)
    F2 = sc * (fn * n2 + f2)
    cf[k, 0] = F0
    cf[k, 1] = F1
    cf[k, 2] = F2
    c0 = n1 * F2 - n2 * F1
    c1 = n2 * F0 - n0 * F2
    c2 = n0 * F1 - n1 * F0
    cf[k, 3] = -aj * c0 - sc * M0
    cf[k, 4] = -aj * c1 - sc * M1
    cf[k, 5] = -aj * c2 - sc * M2
    return (
        F0i - F0,
        F1i - F1,
        F2i - F2,
        T0i + (sc * M0 - ai * c0),
        T1i + (sc * M1 - ai * c1),
        T2i + (sc * M2 - ai * c2),
    )


@njit(cache=True, inline="always")
def write_row_sums(fi, ti, nci, i, F0, F1, F2, T0, T1, T2, nc):
    """Store particle i's force (N), torque (N m) and contact count (a pair kernel: i's side
    of the pairs in its row; the integration: the whole)."""
    fi[i, 0] = F0
    fi[i, 1] = F1
    fi[i, 2] = F2
    ti[i, 0] = T0
    ti[i, 1] = T1
    ti[i, 2] = T2
    nci[i] = nc


# what a particle's row (its sums and their stores) and a touching pair cost in the pair
# kernel, in listed pairs that do not touch, fitted on chunks of the box deck (the fit and
# why rows are not costed as one pair: docs/performance.md, the design measurements)
ROW_COST = 2.0
TOUCH_COST = 11.0
# what a particle and each touching entry it gathers (where it is j) cost in the integration,
# in the same units (the box deck's chunks timed alone, same section)
INT_ROW_COST = 6.0
INT_TOUCH_COST = 1.0
# weights of the integration's cost against the pair kernel's that ``step_chunks`` tries
_INT_WEIGHTS = (0.0, 0.125, 0.25, 0.5, 1.0, 2.0, 4.0)


@njit(cache=True)
def pair_costs(row_start, touch):
    """Cumulative pair-kernel cost (n + 1,) over the particles: ROW_COST a row, one a listed
    pair, TOUCH_COST more a touching one (units of a listed pair that does not touch)."""
    n = row_start.shape[0] - 1
    cost = np.empty(n + 1)
    cost[0] = 0.0
    for i in range(n):
        c = ROW_COST + (row_start[i + 1] - row_start[i])
        for k in range(row_start[i], row_start[i + 1]):
            if touch[k]:
                c += TOUCH_COST
        cost[i + 1] = cost[i] + c
    return cost


@njit(cache=True)
def integration_costs(rev_start, rev_k, touch):
    """Cumulative integration cost (n + 1,) over the particles, in ``pair_costs``' units:
    INT_ROW_COST a particle, INT_TOUCH_COST a touching entry it gathers (where it is j)."""
    n = rev_start.shape[0] - 1
    cost = np.empty(n + 1)
    cost[0] = 0.0
    for i in range(n):
        c = INT_ROW_COST
        for q in range(rev_start[i], rev_start[i + 1]):
            if touch[rev_k[q]]:
                c += INT_TOUCH_COST
        cost[i + 1] = cost[i] + c
    return cost


@njit(cache=True)
def _cut(cost, i_lo, i_hi, pieces, bounds, at):
    """``bounds[at + 1 .. at + pieces - 1]``: the first particles of ``pieces`` runs of equal
    cost between i_lo and i_hi (``cost`` cumulative); ``bounds[at + pieces]`` = i_hi."""
    i = i_lo
    for c in range(1, pieces):
        goal = cost[i_lo] + (cost[i_hi] - cost[i_lo]) * c / pieces
        while i < i_hi and cost[i] < goal:
            i += 1
        bounds[at + c] = i
    bounds[at + pieces] = i_hi


@njit(cache=True)
def pair_chunks(row_start, touch, nchunks):
    """Particle bounds (nchunks + 1,) of chunks of equal pair-kernel work (``pair_costs``),
    so that no thread waits for the one that got the dense part of the packing."""
    cost = pair_costs(row_start, touch)
    n = row_start.shape[0] - 1
    bounds = np.empty(nchunks + 1, np.int64)
    bounds[0] = 0
    _cut(cost, 0, n, nchunks, bounds, 0)
    return bounds


@njit(cache=True)
def step_chunks(row_start, touch, rev_start, rev_k, nchunks, nthreads, shared):
    """Particle bounds (2, nchunks + 1) of a step's chunks: row 0 the pair kernel's, row 1 the
    wall and integration kernels'. Numba hands each of ``nthreads`` threads the same run of
    nchunks / nthreads consecutive chunks in every kernel.

    ``shared`` (a scene whose arrays do not fit in the cache): one set for all three kernels,
    so each thread integrates the grains whose pairs it summed and finds them in its own
    cache (other threads' runs cost the box deck's pair kernel half as much again). The
    threads' runs balance the pair cost plus a weight times the integration's; of the
    weights tried, the one whose slowest pair run plus slowest integration run is least.
    Chunks within a run share its cost equally.

    Not shared (a scene held in the cache, where a grain changing thread costs little): each
    kernel's own balance, ``pair_chunks`` and chunks of equal integration cost
    (``integration_costs``). One thread, or nchunks not a multiple of nthreads: ``pair_chunks``
    in both rows."""
    n = row_start.shape[0] - 1
    bounds = np.empty((2, nchunks + 1), np.int64)
    bounds[:, 0] = 0
    pcost = pair_costs(row_start, touch)
    if nthreads <= 1 or nchunks % nthreads != 0:
        _cut(pcost, 0, n, nchunks, bounds[0], 0)
        bounds[1] = bounds[0]
        return bounds
    icost = integration_costs(rev_start, rev_k, touch)
    if not shared:
        _cut(pcost, 0, n, nchunks, bounds[0], 0)
        _cut(icost, 0, n, nchunks, bounds[1], 0)
        return bounds
    runs = np.empty(nthreads + 1, np.int64)
    best = np.empty(nthreads + 1, np.int64)
    cost = np.empty(n + 1)
    best_time = np.inf
    best_weight = 0.0
    for lam in _INT_WEIGHTS:
        for i in range(n + 1):
            cost[i] = pcost[i] + lam * icost[i]
        runs[0] = 0
        _cut(cost, 0, n, nthreads, runs, 0)
        slowest_p = 0.0
        slowest_i = 0.0
        for t in range(nthreads):
            slowest_p = max(slowest_p, pcost[runs[t + 1]] - pcost[runs[t]])
            slowest_i = max(slowest_i, icost[runs[t + 1]] - icost[runs[t]])
        if slowest_p + slowest_i < best_time:
            best_time = slowest_p + slowest_i
            best_weight = lam
            best[:] = runs
    for i in range(n + 1):
        cost[i] = pcost[i] + best_weight * icost[i]
    per = nchunks // nthreads
    for t in range(nthreads):
        bounds[0, t * per] = best[t]
        _cut(cost, best[t], best[t + 1], per, bounds[0], t * per)
    bounds[1] = bounds[0]
    return bounds


def equal_chunks(n, nchunks):
    """Bounds (nchunks + 1,) of chunks of equal particle counts: ``c n // nchunks``."""
    return (np.arange(nchunks + 1, dtype=np.int64) * n) // nchunks


def pair_forces(pair_force, kind="threaded"):
    """The shared pair kernel around a law's ``pair_force`` (the contract's signature, see
    ``femdem.dem.laws``), threaded or serial (``binding.KINDS``)."""
    return bind(_pair_forces, kind, pair_force=pair_force)


def _pair_forces(
    p,
    x,
    v,
    w,
    r,
    inv_m,
    share,
    length_scale,
    row_start,
    nbr,
    hist,
    touch,
    cf,
    fi,
    ti,
    nci,
    events,
    reach,
    dt,
    bounds,
    out,
):
    """Forces of all listed pairs, in the chunks of particles ``bounds[c]:bounds[c + 1]``:
    ``cf[k]`` gets j's side of entry k, ``fi``, ``ti`` (n, 3) and ``nci`` (n,) each particle's
    own side summed over its row (force, torque, touching pairs; every row is written).
    ``out[c]`` gets (strain energy, normal and tangential
    dissipation, number of active pairs) of chunk c. ``share`` is each particle's DEM share
    (1 - w in a bridging shell, 1 elsewhere); a pair's force, energy and dissipation are
    scaled by the mean share of its two particles (the share at the contact point for a
    linear ramp and equal radii). The law's own state (springs, slip) is kept unscaled.
    ``length_scale`` (each grain's factor on the law's lengths) is in the signature every
    pair kernel shares; the plain laws do not read it (``ContactLaw.reads_length_scale``)."""
    for c in prange(bounds.shape[0] - 1):
        i0 = bounds[c]
        i1 = bounds[c + 1]
        es = 0.0
        dn = 0.0
        dtg = 0.0
        na = 0.0
        for i in range(i0, i1):
            xi0 = x[i, 0]
            xi1 = x[i, 1]
            xi2 = x[i, 2]
            ri = r[i]
            F0 = F1 = F2 = T0 = T1 = T2 = 0.0
            nc = 0
            for k in range(row_start[i], row_start[i + 1]):
                j = nbr[k]
                d0 = x[j, 0] - xi0
                d1 = x[j, 1] - xi1
                d2 = x[j, 2] - xi2
                dd = d0 * d0 + d1 * d1 + d2 * d2
                rsum = ri + r[j]
                cut = rsum + reach
                # two immovable particles (fixed or driven from outside) need no force: it
                # would act on nothing, and a driven shell would hand it on to the continuum
                if dd >= cut * cut or dd == 0.0 or (inv_m[i] == 0.0 and inv_m[j] == 0.0):
                    if touch[k]:
                        touch[k] = 0
                        for h in range(hist.shape[1]):
                            hist[k, h] = 0.0
                    continue
                n0, n1, n2, delta, ai, aj, vr0, vr1, vr2, vn = contact_kinematics(
                    v, w, i, j, ri, r[j], d0, d1, d2, dd
                )
                fn, f0, f1, f2, e, edn, edt = pair_force(
                    p,
                    ri,
                    r[j],
                    inv_m[i],
                    inv_m[j],
                    delta,
                    n0,
                    n1,
                    n2,
                    vn,
                    vr0 - vn * n0,
                    vr1 - vn * n1,
                    vr2 - vn * n2,
                    dt,
                    hist,
                    k,
                )
                sc = 0.5 * (share[i] + share[j])
                F0, F1, F2, T0, T1, T2 = write_pair_record(
                    cf,
                    k,
                    sc,
                    fn,
                    f0,
                    f1,
                    f2,
                    n0,
                    n1,
                    n2,
                    ai,
                    aj,
                    0.0,
                    0.0,
                    0.0,
                    F0,
                    F1,
                    F2,
                    T0,
                    T1,
                    T2,
                )
                nc += 1
                touch[k] = 1
                es += sc * e
                dn += sc * edn
                dtg += sc * edt
                na += 1.0
            write_row_sums(fi, ti, nci, i, F0, F1, F2, T0, T1, T2, nc)
        out[c, O_STRAIN] = es
        out[c, O_DN] = dn
        out[c, O_DT] = dtg
        out[c, O_ACTIVE] = na


@njit(cache=True, inline="always")
def _wall_contact_force(
    pair_force,
    wp,
    wh,
    g,
    i,
    delta,
    n0,
    n1,
    n2,
    vw0,
    vw1,
    vw2,
    part,
    x,
    v,
    w,
    r,
    inv_m,
    dt,
    fw,
    tw,
    ncw,
    out,
    c,
    o,
    base,
):
    """One particle-wall contact (overlap delta, normal n from the particle to the wall, wall
    velocity vw at the contact): adds the force and torque on particle i to fw, tw, counts
    it in ncw and adds the reaction and energies to chunk c's row of ``out``. ``delta`` is the
    geometric overlap; the wall's activation gap (``g[GAP]``) is added here."""
    delta += g[GAP]
    if delta <= 0.0:
        for h in range(wh.shape[1]):  # forget the state of a released contact
            if wh[i, h] != 0.0:
                wh[i, h] = 0.0
        return
    ri = r[i]
    ai = ri - 0.5 * delta
    # wall contact point velocity relative to the particle's: v_w - v_i - w_i x (ai n)
    vr0 = vw0 - v[i, 0] - ai * (w[i, 1] * n2 - w[i, 2] * n1)
    vr1 = vw1 - v[i, 1] - ai * (w[i, 2] * n0 - w[i, 0] * n2)
    vr2 = vw2 - v[i, 2] - ai * (w[i, 0] * n1 - w[i, 1] * n0)
    vn = vr0 * n0 + vr1 * n1 + vr2 * n2
    fn, f0, f1, f2, e, edn, edt = pair_force(
        wp,
        ri,
        -1.0,
        inv_m[i],
        0.0,
        delta,
        n0,
        n1,
        n2,
        vn,
        vr0 - vn * n0,
        vr1 - vn * n1,
        vr2 - vn * n2,
        dt,
        wh,
        i,
    )
    # force on the wall
    W0 = fn * n0 + f0
    W1 = fn * n1 + f1
    W2 = fn * n2 + f2
    fw[i, 0] -= W0
    fw[i, 1] -= W1
    fw[i, 2] -= W2
    tw[i, 0] -= ai * (n1 * W2 - n2 * W1)
    tw[i, 1] -= ai * (n2 * W0 - n0 * W2)
    tw[i, 2] -= ai * (n0 * W1 - n1 * W0)
    ncw[i] += 1
    out[c, o + 0] += W0
    out[c, o + 1] += W1
    out[c, o + 2] += W2
    # moment about the wall's reference point
    c0 = x[i, 0] + ai * n0 - g[0]
    c1 = x[i, 1] + ai * n1 - g[1]
    c2 = x[i, 2] + ai * n2 - g[2]
    out[c, o + 3] += c1 * W2 - c2 * W1
    out[c, o + 4] += c2 * W0 - c0 * W2
    out[c, o + 5] += c0 * W1 - c1 * W0
    out[c, o + 6] += fn
    out[c, o + 8] += 1.0
    if part == 0:
        out[c, o + 9] += W0
        out[c, o + 10] += W1
        out[c, o + 11] += W2
    out[c, base + E_WALL] += e
    out[c, base + D_WALL_N] += edn
    out[c, base + D_WALL_T] += edt
    # power the wall puts into the particle: (-W) . v_wall
    out[c, base + W_WALL] -= (W0 * vw0 + W1 * vw1 + W2 * vw2) * dt
    out[c, o + 7] += max(fn, 0.0) / delta  # secant stiffness, for servo gains


def wall_forces(pair_force, kind="threaded"):
    """The wall-contact kernel (``_wall_forces``) around a law's ``pair_force``."""
    return bind(_wall_forces, kind, pair_force=pair_force, wall_contact=wall_contact_function())


def _wall_forces(
    wparams,
    wkind,
    wgeom,
    wvel,
    whist,
    wall_start,
    wall_rows,
    x,
    v,
    w,
    r,
    inv_m,
    fw,
    tw,
    ncw,
    dt,
    bounds,
    out,
):
    """Particle-wall contact forces: ``fw``, ``tw`` (n, 3) get each listed particle's wall
    force and torque, ``ncw`` its wall contacts (the rows of particles on no list must be
    zero: they are not touched); ``out[c]`` is zeroed and gets, per wall, N_REACT
    reaction values and the wall energy slots (``integrate`` adds the rest). Wall ``wi``
    looks only at its list ``wall_rows[wall_start[wi]:wall_start[wi + 1]]`` (sorted rows
    of the particles near it). Looped wall by wall so each wall kind's contact function runs
    in a loop of its own."""
    nw = wkind.shape[0]
    base = nw * N_REACT
    for c in prange(bounds.shape[0] - 1):
        i0 = bounds[c]
        i1 = bounds[c + 1]
        for s in range(out.shape[1]):
            out[c, s] = 0.0
        # only listed particles can touch a wall: zero their rows (all of them, before any
        # wall adds to a particle on two lists); the rest stay zero from the list's making
        for wi in range(nw):
            lst = wall_rows[wall_start[wi] : wall_start[wi + 1]]
            for q in range(
                wall_start[wi] + np.searchsorted(lst, i0), wall_start[wi] + np.searchsorted(lst, i1)
            ):
                i = wall_rows[q]
                fw[i, 0] = 0.0
                fw[i, 1] = 0.0
                fw[i, 2] = 0.0
                tw[i, 0] = 0.0
                tw[i, 1] = 0.0
                tw[i, 2] = 0.0
                ncw[i] = 0
        for wi in range(nw):
            g = wgeom[wi]
            wv = wvel[wi]
            wh = whist[wi]
            wp = wparams[wi]
            o = wi * N_REACT
            kind = wkind[wi]
            lst = wall_rows[wall_start[wi] : wall_start[wi + 1]]
            q0 = wall_start[wi] + np.searchsorted(lst, i0)
            q1 = wall_start[wi] + np.searchsorted(lst, i1)
            if kind == PLANE:
                for q in range(q0, q1):
                    i = wall_rows[q]
                    delta, n0, n1, n2, vw0, vw1, vw2, part = plane_contact(
                        g, wv, x[i, 0], x[i, 1], x[i, 2], r[i]
                    )
                    _wall_contact_force(
                        pair_force,
                        wp,
                        wh,
                        g,
                        i,
                        delta,
                        n0,
                        n1,
                        n2,
                        vw0,
                        vw1,
                        vw2,
                        part,
                        x,
                        v,
                        w,
                        r,
                        inv_m,
                        dt,
                        fw,
                        tw,
                        ncw,
                        out,
                        c,
                        o,
                        base,
                    )
            elif kind == CYLINDER:
                for q in range(q0, q1):
                    i = wall_rows[q]
                    delta, n0, n1, n2, vw0, vw1, vw2, part = cylinder_contact(
                        g, wv, x[i, 0], x[i, 1], x[i, 2], r[i]
                    )
                    _wall_contact_force(
                        pair_force,
                        wp,
                        wh,
                        g,
                        i,
                        delta,
                        n0,
                        n1,
                        n2,
                        vw0,
                        vw1,
                        vw2,
                        part,
                        x,
                        v,
                        w,
                        r,
                        inv_m,
                        dt,
                        fw,
                        tw,
                        ncw,
                        out,
                        c,
                        o,
                        base,
                    )
            else:
                for q in range(q0, q1):
                    i = wall_rows[q]
                    delta, n0, n1, n2, vw0, vw1, vw2, part = wall_contact(
                        kind, g, wv, x[i, 0], x[i, 1], x[i, 2], r[i]
                    )
                    _wall_contact_force(
                        pair_force,
                        wp,
                        wh,
                        g,
                        i,
                        delta,
                        n0,
                        n1,
                        n2,
                        vw0,
                        vw1,
                        vw2,
                        part,
                        x,
                        v,
                        w,
                        r,
                        inv_m,
                        dt,
                        fw,
                        tw,
                        ncw,
                        out,
                        c,
                        o,
                        base,
                    )


@njit(cache=True, inline="always")
def larger(most, a):
    """The larger of ``most`` and ``a``, inf if ``a`` is NaN (a NaN must end the run)."""
    if a > most or a != a:
        return a if a == a else np.inf
    return most


@njit(cache=True, inline="always")
def _track_speed(v0, v1, v2, most):
    """The larger of ``most`` and the squared speed |v|^2 (inf if NaN)."""
    return larger(most, v0 * v0 + v1 * v1 + v2 * v2)


@njit(cache=True)
def max_travel2(x, x_ref):
    """The largest squared distance (m^2) a particle has moved since the list was built
    (inf if a position is NaN)."""
    most = 0.0
    for i in range(x.shape[0]):
        e0 = x[i, 0] - x_ref[i, 0]
        e1 = x[i, 1] - x_ref[i, 1]
        e2 = x[i, 2] - x_ref[i, 2]
        most = larger(most, e0 * e0 + e1 * e1 + e2 * e2)
    return most


@njit(cache=True, inline="always")
def _leapfrog(va, Fa, inv, alpha, c_visc, dt):
    """One velocity component over a step: (new velocity, mid-step velocity, damping force),
    under force Fa, local damping alpha |Fa| against the motion and a dashpot c_visc va
    (inv: inverse mass or inertia). Without branches on the sign of va: in a packing the
    velocities' signs are random, and mispredicted branches made this loop twice as slow."""
    fd = -alpha * math.copysign(abs(Fa), va) - c_visc * va
    if va == 0.0:  # (no local damping at rest)
        fd = -c_visc * va
    vn = va + (Fa + fd) * inv * dt
    return vn, 0.5 * (va + vn), fd


@njit(cache=True, inline="always")
def _free_leapfrog(va, Fa, inv, alpha, c_visc, dt):
    """``_leapfrog`` without damping (alpha = c_visc = 0): the same numbers, less arithmetic."""
    vn = va + Fa * inv * dt
    return vn, 0.5 * (va + vn), 0.0


@njit(cache=True, inline="always")
def _on():
    return True


@njit(cache=True, inline="always")
def _off():
    return False


# what ``integrate`` binds in ``_integrate``: the velocity update and whether damping is on
velocity_step = damping_on = unbound


def integrate(damped=True, kind="threaded"):
    """The integration kernel (``_integrate``), threaded or serial (``binding.KINDS``); with
    ``damped`` False (no local or viscous damping in the scene) its damping arithmetic and
    sums are left out, which makes it a third faster on a scene held in cache."""
    return bind(
        _integrate,
        kind,
        velocity_step=_leapfrog if damped else _free_leapfrog,
        damping_on=_on if damped else _off,
    )


def _integrate(
    x,
    v,
    w,
    f,
    t,
    r,
    m,
    inv_m,
    inv_i,
    flags,
    ncontact,
    fext,
    use_fext,
    fw,
    tw,
    ncw,
    rev_start,
    rev_k,
    touch,
    cf,
    g0,
    g1,
    g2,
    dt,
    alpha,
    visc,
    base,
    bounds,
    out,
):
    """Gather pair and wall forces, add gravity and damping, and advance one leapfrog step.
    ``f``, ``t``, ``ncontact`` come in holding the pair kernel's row sums (each particle's
    side of the pairs in its own row) and leave holding its whole force, torque and contacts.

    Velocities live at half steps: v(t+dt/2) = v(t-dt/2) + a(t) dt, x(t+dt) = x(t) + v(t+dt/2) dt.
    Energies use the mid-step velocity (v(t-dt/2) + v(t+dt/2))/2, so each force's work in a
    step is F(t).v_mid dt and the kinetic energy change equals the total work exactly.
    Adds the energy slots at ``out[c, base:]`` (after ``wall_forces`` zeroed the row).
    ``fext`` is read only when ``use_fext`` is true and a particle's wall force only when
    it has wall contacts, and the chunk's sums are kept in registers until its end: memory
    traffic and branches set this loop's time, not arithmetic. The list's rebuild is judged from the
    largest speed (``out[c, base + MAX_SPEED2]``), not by reading every position's reference.
    """
    for c in prange(bounds.shape[0] - 1):
        i0 = bounds[c]
        i1 = bounds[c + 1]
        s_kt = 0.0
        s_kr = 0.0
        s_grav = 0.0
        s_ext = 0.0
        s_damp = 0.0
        s_drv = 0.0
        most = out[c, base + MAX_SPEED2]
        for i in range(i0, i1):
            fixed = (flags[i] & FIXED) != 0
            driven = (flags[i] & DRIVEN) != 0
            locked = (flags[i] & SPIN_LOCKED) != 0
            F0 = f[i, 0] + m[i] * g0
            F1 = f[i, 1] + m[i] * g1
            F2 = f[i, 2] + m[i] * g2
            e0 = 0.0
            e1 = 0.0
            e2 = 0.0
            if use_fext:
                e0 = fext[i, 0]
                e1 = fext[i, 1]
                e2 = fext[i, 2]
                F0 += e0
                F1 += e1
                F2 += e2
            T0 = t[i, 0]
            T1 = t[i, 1]
            T2 = t[i, 2]
            nc = ncontact[i]
            if ncw[i] > 0:
                nc += ncw[i]
                F0 += fw[i, 0]
                F1 += fw[i, 1]
                F2 += fw[i, 2]
                T0 += tw[i, 0]
                T1 += tw[i, 1]
                T2 += tw[i, 2]
            F0, F1, F2, T0, T1, T2, nc = add_sides(
                rev_start, rev_k, touch, cf, i, F0, F1, F2, T0, T1, T2, nc
            )
            write_row_sums(f, t, ncontact, i, F0, F1, F2, T0, T1, T2, nc)
            if fixed:
                v[i, 0] = 0.0
                v[i, 1] = 0.0
                v[i, 2] = 0.0
                w[i, 0] = 0.0
                w[i, 1] = 0.0
                w[i, 2] = 0.0
                continue
            if driven:
                # velocity prescribed from outside: only move, doing work -F.v dt on the rest
                # (contact forces only: weight and applied loads act on the driver)
                s_drv -= (
                    (F0 - m[i] * g0 - e0) * v[i, 0]
                    + (F1 - m[i] * g1 - e1) * v[i, 1]
                    + (F2 - m[i] * g2 - e2) * v[i, 2]
                ) * dt
                x[i, 0] += v[i, 0] * dt
                x[i, 1] += v[i, 1] * dt
                x[i, 2] += v[i, 2] * dt
                # a driven grain's travel counts for the list rebuild like any other
                most = _track_speed(v[i, 0], v[i, 1], v[i, 2], most)
                continue
            mi = m[i]
            im = inv_m[i]
            cm = visc * mi
            v0, m0, d0 = velocity_step(v[i, 0], F0, im, alpha, cm, dt)
            v1, m1, d1 = velocity_step(v[i, 1], F1, im, alpha, cm, dt)
            v2, m2, d2 = velocity_step(v[i, 2], F2, im, alpha, cm, dt)
            v[i, 0] = v0
            v[i, 1] = v1
            v[i, 2] = v2
            x[i, 0] += v0 * dt
            x[i, 1] += v1 * dt
            x[i, 2] += v2 * dt
            s_kt += 0.5 * mi * (m0 * m0 + m1 * m1 + m2 * m2)
            s_grav += mi * (g0 * m0 + g1 * m1 + g2 * m2) * dt
            if use_fext:
                s_ext += (e0 * m0 + e1 * m1 + e2 * m2) * dt
            dd = 0.0
            if damping_on():
                dd = -(d0 * m0 + d1 * m1 + d2 * m2) * dt
            if locked:
                w[i, 0] = 0.0
                w[i, 1] = 0.0
                w[i, 2] = 0.0
            else:
                ii = inv_i[i]
                # viscous damping of rotation at the rate of translation's (one division per
                # particle, and none without viscous damping)
                cv = visc / ii if damping_on() and visc > 0.0 and ii > 0.0 else 0.0
                w0, q0, t0 = velocity_step(w[i, 0], T0, ii, alpha, cv, dt)
                w1, q1, t1 = velocity_step(w[i, 1], T1, ii, alpha, cv, dt)
                w2, q2, t2 = velocity_step(w[i, 2], T2, ii, alpha, cv, dt)
                w[i, 0] = w0
                w[i, 1] = w1
                w[i, 2] = w2
                if damping_on():
                    dd -= (t0 * q0 + t1 * q1 + t2 * q2) * dt
                if ii > 0.0:
                    s_kr += 0.5 * (q0 * q0 + q1 * q1 + q2 * q2) / ii
            if damping_on():
                s_damp += dd
            most = _track_speed(v0, v1, v2, most)
        out[c, base + E_KIN_T] += s_kt
        out[c, base + E_KIN_R] += s_kr
        out[c, base + W_GRAV] += s_grav
        out[c, base + W_EXT] += s_ext
        out[c, base + D_DAMP] += s_damp
        out[c, base + W_DRIVEN] += s_drv
        out[c, base + MAX_SPEED2] = most


def stiffness_rows(
    pair_stiffness,
    p,
    wparams,
    wkind,
    wgeom,
    wvel,
    x,
    r,
    inv_m,
    inv_i,
    share,
    row_start,
    nbr,
    reach,
    wall_reach,
):
    """Gershgorin bound on the largest squared eigenfrequency (1/s^2) of the linearised
    contact network, per particle: the block row sums of M^-1/2 K M^-1/2 over the
    translational and rotational degrees of freedom. Pairs within ``reach`` of touching
    count as contacts, walls within ``wall_reach``. (The pair sums, then the walls and the
    rows: ``stiffness_pair_sums``, ``stiffness_rows_from``.)"""
    acc_t, acc_r = stiffness_pair_sums(
        pair_stiffness, p, x, r, inv_m, inv_i, share, row_start, nbr, reach
    )
    return stiffness_rows_from(
        pair_stiffness, acc_t, acc_r, wparams, wkind, wgeom, wvel, x, r, inv_m, inv_i, wall_reach
    )


def stiffness_pair_sums(pair_stiffness, *args):
    """``_stiffness_pair_sums(*args)`` with the law's ``pair_stiffness`` bound: per particle,
    the translational and rotational sums over its pairs (a sum over ranks adds up)."""
    return bind(_stiffness_pair_sums, "threaded", pair_stiffness=pair_stiffness)(*args)


def stiffness_rows_from(pair_stiffness, *args):
    """``_stiffness_rows_from(*args)`` with the law's ``pair_stiffness`` bound: the rows from
    the pair sums, with the walls' terms."""
    return bind(
        _stiffness_rows_from,
        "threaded",
        pair_stiffness=pair_stiffness,
        wall_contact=wall_contact_function(),
    )(*args)


def _stiffness_pair_sums(p, x, r, inv_m, inv_i, share, row_start, nbr, reach):
    n = r.shape[0]
    acc_t = np.zeros(n)
    acc_r = np.zeros(n)
    # pair contributions, gathered per particle without races: each pair is visited from
    # its row (for i) and written for j in a second pass
    contrib = np.zeros((nbr.shape[0], 2))
    for i in prange(n):
        for k in range(row_start[i], row_start[i + 1]):
            j = nbr[k]
            d0 = x[j, 0] - x[i, 0]
            d1 = x[j, 1] - x[i, 1]
            d2 = x[j, 2] - x[i, 2]
            d = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            delta = r[i] + r[j] - d
            if delta <= -reach:
                continue
            kn, kt = pair_stiffness(p, r[i], r[j], delta)
            sc = 0.5 * (share[i] + share[j])
            kn *= sc
            kt *= sc
            kmax = max(kn, kt)
            smi = math.sqrt(inv_m[i])
            smj = math.sqrt(inv_m[j])
            sri = r[i] * math.sqrt(inv_i[i])
            srj = r[j] * math.sqrt(inv_i[j])
            trans = kmax * (smi + smj) + kt * (sri + srj)
            rot = kt * (smi + smj) + kt * (sri + srj)
            contrib[k, 0] = trans
            contrib[k, 1] = rot
    for i in range(n):
        for k in range(row_start[i], row_start[i + 1]):
            j = nbr[k]
            acc_t[i] += contrib[k, 0]
            acc_r[i] += contrib[k, 1]
            acc_t[j] += contrib[k, 0]
            acc_r[j] += contrib[k, 1]
    return acc_t, acc_r


def _stiffness_rows_from(acc_t, acc_r, wparams, wkind, wgeom, wvel, x, r, inv_m, inv_i, wall_reach):
    n = r.shape[0]
    rows = np.zeros(n)
    for i in prange(n):
        st = acc_t[i]
        sr = acc_r[i]
        for wi in range(wkind.shape[0]):
            delta, n0, n1, n2, a, b, cc, part = wall_contact(
                wkind[wi], wgeom[wi], wvel[wi], x[i, 0], x[i, 1], x[i, 2], r[i]
            )
            delta += wgeom[wi, GAP]
            if delta <= -wall_reach:
                continue
            kn, kt = pair_stiffness(wparams[wi], r[i], -1.0, delta)
            st += max(kn, kt) * math.sqrt(inv_m[i]) + kt * r[i] * math.sqrt(inv_i[i])
            sr += kt * (math.sqrt(inv_m[i]) + r[i] * math.sqrt(inv_i[i]))
        rows[i] = max(math.sqrt(inv_m[i]) * st, r[i] * math.sqrt(inv_i[i]) * sr)
    return rows


@njit(cache=True, inline="always")
def add_sides(rev_start, rev_k, touch, cf, i, F0, F1, F2, T0, T1, T2, nc):
    """(F, T, n) plus particle i's side of the touching list entries where it is j (``cf``)."""
    for q in range(rev_start[i], rev_start[i + 1]):
        k = rev_k[q]
        if touch[k]:
            F0 += cf[k, 0]
            F1 += cf[k, 1]
            F2 += cf[k, 2]
            T0 += cf[k, 3]
            T1 += cf[k, 4]
            T2 += cf[k, 5]
            nc += 1
    return F0, F1, F2, T0, T1, T2, nc


@njit(cache=True)
def pack_rows(rows, x, v, w, out):
    """``out[k]`` = (x, v, w) of grain ``rows[k]`` (9 numbers a row: m, m/s, rad/s): what a
    rank lends to the rank below as ghosts each step (numpy's fancy indexing costs ~0.1 ms
    per thousand grains here, on the path every rank waits along)."""
    for k in range(rows.size):
        i = rows[k]
        for c in range(3):
            out[k, c] = x[i, c]
            out[k, 3 + c] = v[i, c]
            out[k, 6 + c] = w[i, c]


@njit(cache=True)
def unpack_rows(rows_in, i0, x, v, w):
    """Rows ``i0``.. of x, v, w set from ``rows_in`` (the ``pack_rows`` layout): the ghosts
    taking their owners' new kinematics."""
    for k in range(rows_in.shape[0]):
        i = i0 + k
        for c in range(3):
            x[i, c] = rows_in[k, c]
            v[i, c] = rows_in[k, 3 + c]
            w[i, c] = rows_in[k, 6 + c]


@njit(cache=True)
def add_rows(rows, back, f, t, nc):
    """Grain ``rows[k]`` takes ``back[k]`` = (F (N), T (N m), contact count): the pairs a lower
    rank computed on this rank's lent grains (``gather_sides``' layout)."""
    for k in range(rows.size):
        i = rows[k]
        for c in range(3):
            f[i, c] += back[k, c]
            t[i, c] += back[k, 3 + c]
        nc[i] += int(back[k, 6])


@njit(cache=True)
def gather_sides(i0, i1, rev_start, rev_k, touch, cf, out):
    """The force (N), torque (N m) and contact count on particles i0..i1-1 from the touching
    list entries where they are j (``cf``, j's side of each entry): ``out[i - i0]`` = (F, T, n).
    Ghost grains have no row of their own, so this is all the pairs put on them."""
    for i in range(i0, i1):
        F0, F1, F2, T0, T1, T2, nc = add_sides(
            rev_start, rev_k, touch, cf, i, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0
        )
        o = i - i0
        out[o, 0] = F0
        out[o, 1] = F1
        out[o, 2] = F2
        out[o, 3] = T0
        out[o, 4] = T1
        out[o, 5] = T2
        out[o, 6] = nc
