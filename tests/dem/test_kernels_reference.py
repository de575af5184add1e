"""The pure-Python references of the kernels, in one place: the Numba step against a
plain-Python step of the same equations (linear law with dashpots and friction, one floor,
gravity, local damping) on a small frictional scene; the balanced pair chunks; the soft-rock
pair kernel (bonds, far field, handover) against its reference on a bonded cluster."""

import math

import numpy as np
import pytest

from femdem.dem import BondDamageLaw, LinearLaw, Particles, Plane, Simulation
from femdem.dem.laws.linear import P_GA
from femdem.dem.softrock import SoftRock
from femdem.dem.softrock import bond as B
from femdem.dem.softrock.law import H_BOND, H_OFF, H_S, H_T, linear_pair_force

KN, KS, MU, GN, GT, ALPHA = 2e3, 1e3, 0.4, 50.0, 30.0, 0.2
G = np.array([0.0, 0.0, -9.81])


def rotate(s, n):
    r = s - np.dot(s, n) * n
    nr, ns = np.linalg.norm(r), np.linalg.norm(s)
    return r * (ns / nr) if nr > 0 and ns > 0 else r


def contact(s, n, vr, meff, delta, dt):
    """Force on the second body and the new spring, for overlap delta along n (first -> second)."""
    vn = np.dot(vr, n)
    vt = vr - vn * n
    fn = KN * delta - GN * meff * vn
    t = rotate(s, n) - KS * vt * dt
    f = t - GT * meff * vt
    cap = MU * max(fn, 0.0)
    if np.linalg.norm(f) > cap:
        f = f * cap / np.linalg.norm(f)
        t = f + GT * meff * vt
    return fn * n + f, t


def reference_step(x, v, w, r, m, I, springs, wall_springs, dt):
    n_p = len(r)
    F = m[:, None] * G
    T = np.zeros((n_p, 3))
    new_springs = {}
    for i in range(n_p):
        for j in range(i + 1, n_p):
            d = x[j] - x[i]
            dist = np.linalg.norm(d)
            delta = r[i] + r[j] - dist
            if delta <= 0:
                continue
            n = d / dist
            ai, aj = r[i] - delta / 2, r[j] - delta / 2
            vr = v[j] - v[i] - np.cross(aj * w[j] + ai * w[i], n)
            meff = m[i] * m[j] / (m[i] + m[j])
            Fj, s = contact(springs.get((i, j), np.zeros(3)), n, vr, meff, delta, dt)
            new_springs[(i, j)] = s
            F[i] -= Fj
            F[j] += Fj
            T[i] += np.cross(ai * n, -Fj)
            T[j] += np.cross(-aj * n, Fj)
    new_wall = {}
    for i in range(n_p):
        delta = r[i] - x[i, 2]
        if delta <= 0:
            continue
        n = np.array([0.0, 0.0, -1.0])
        ai = r[i] - delta / 2
        vr = -v[i] - np.cross(ai * w[i], n)
        Fw, s = contact(wall_springs.get(i, np.zeros(3)), n, vr, m[i], delta, dt)
        new_wall[i] = s
        F[i] -= Fw
        T[i] += np.cross(ai * n, -Fw)
    v2 = v + (F - ALPHA * np.abs(F) * np.sign(v)) / m[:, None] * dt
    w2 = w + (T - ALPHA * np.abs(T) * np.sign(w)) / I[:, None] * dt
    return x + v2 * dt, v2, w2, new_springs, new_wall


def test_step_matches_python_reference():
    rng = np.random.default_rng(7)
    # a slightly overlapping lattice of polydisperse grains touching a floor
    g = np.arange(4) * 0.99e-3
    x = np.stack(np.meshgrid(g, g, g + 0.49e-3, indexing="ij"), -1).reshape(-1, 3)
    n = len(x)
    x += rng.normal(0, 1e-6, x.shape)
    r = rng.uniform(0.495e-3, 0.5e-3, n)
    p = Particles(
        x,
        r,
        density=2500.0,
        velocities=rng.normal(0, 0.05, (n, 3)),
        spins=rng.normal(0, 20, (n, 3)),
    )
    law = LinearLaw(kn=KN, ks=KS, mu=MU, gamma_n=GN, gamma_t=GT)
    sim = Simulation(
        p,
        law,
        [Plane([0, 0, 0], [0, 0, 1])],
        gravity=tuple(G),
        dt=2e-6,
        local_damping=ALPHA,
        initial_wall_overlap=1.0,
    )
    sim.run(5)  # build up tangential springs
    P = sim.p
    springs = {}
    for i in range(P.n):
        for k in range(sim.row_start[i], sim.row_start[i + 1]):
            if sim.touch[k]:
                springs[(i, int(sim.nbr[k]))] = sim.hist[k].copy()
    wall_springs = {i: sim.whist[0, i].copy() for i in range(P.n) if sim.whist[0, i].any()}
    assert sum(np.linalg.norm(s) > 0 for s in springs.values()) >= 5, (
        "the scene needs loaded springs"
    )
    ref = reference_step(
        P.x.copy(), P.v.copy(), P.w.copy(), P.r, P.m, P.inertia, springs, wall_springs, sim.dt
    )
    sim.step()
    scale_v = np.abs(ref[1]).max()
    np.testing.assert_allclose(P.x, ref[0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(P.v, ref[1], rtol=0, atol=1e-11 * scale_v)
    np.testing.assert_allclose(P.w, ref[2], rtol=0, atol=1e-11 * np.abs(ref[2]).max())


def reference_pair_costs(row_start, touch, row_cost, touch_cost):
    """Each particle's pair-kernel cost in plain Python: row_cost + its listed pairs +
    touch_cost per touching one."""
    return [
        row_cost
        + (row_start[i + 1] - row_start[i])
        + touch_cost * sum(1 for k in range(row_start[i], row_start[i + 1]) if touch[k])
        for i in range(len(row_start) - 1)
    ]


def reference_integration_costs(rev_start, rev_k, touch, K):
    """Each particle's integration cost in plain Python: INT_ROW_COST + INT_TOUCH_COST per
    touching entry where it is j."""
    return [
        K.INT_ROW_COST
        + K.INT_TOUCH_COST
        * sum(1 for e in range(rev_start[i], rev_start[i + 1]) if touch[rev_k[e]])
        for i in range(len(rev_start) - 1)
    ]


def reference_pair_chunks(row_start, touch, nchunks, row_cost, touch_cost):
    """Chunk bounds of equal pair-kernel work in plain Python (``reference_pair_costs``):
    bound c is the first particle whose cumulative cost (work before it) reaches c/nchunks of
    the total."""
    n = len(row_start) - 1
    cum = [0.0]
    for c in reference_pair_costs(row_start, touch, row_cost, touch_cost):
        cum.append(cum[-1] + c)
    bounds = [0]
    for c in range(1, nchunks):
        bounds.append(next((i for i in range(n + 1) if cum[i] >= cum[n] * c / nchunks), n))
    return bounds + [n]


def test_pair_chunks_balance_the_work():
    """Chunks of a list whose touching pairs crowd into the first particles: the bounds
    equal the Python reference's, cover every particle once, and no chunk carries more than
    its share plus one particle's cost."""
    from femdem.dem import kernels as K

    rng = np.random.default_rng(4)
    n = 500
    counts = rng.integers(0, 8, n)
    row_start = np.zeros(n + 1, np.int64)
    row_start[1:] = np.cumsum(counts)
    m = int(row_start[-1])
    touch = (rng.random(m) < np.where(np.arange(m) < m // 5, 0.9, 0.02)).astype(np.uint8)
    cost = np.array(
        [
            K.ROW_COST + counts[i] + K.TOUCH_COST * touch[row_start[i] : row_start[i + 1]].sum()
            for i in range(n)
        ]
    )
    for nchunks in (1, 3, 8, 40):
        bounds = K.pair_chunks(row_start, touch, nchunks)
        assert bounds.tolist() == reference_pair_chunks(
            row_start, touch, nchunks, K.ROW_COST, K.TOUCH_COST
        )
        assert bounds[0] == 0 and bounds[-1] == n and np.all(np.diff(bounds) >= 0)
        per_chunk = np.array([cost[a:b].sum() for a, b in zip(bounds[:-1], bounds[1:])])
        assert per_chunk.max() <= cost.sum() / nchunks + cost.max() + 1e-9
    balanced = K.pair_chunks(row_start, touch, 8)
    even = np.linspace(0, n, 9).astype(int)
    heaviest = lambda b: max(cost[i:j].sum() for i, j in zip(b[:-1], b[1:]))  # noqa: E731
    assert heaviest(balanced) < 0.7 * heaviest(even), (
        "balanced chunks must beat equal particle counts here"
    )


def reference_step_chunks(row_start, rev_start, rev_k, touch, nchunks, nthreads, shared, K):
    """The step's chunks in plain Python, [pair kernel's bounds, wall and integration
    kernels' bounds]: per-grain pair cost p (``reference_pair_costs``) and integration cost q
    (``reference_integration_costs``). Shared: for each weight, thread runs of equal
    p + weight q; the weight whose slowest pair run plus slowest integration run is least (the
    first on a tie); each run cut into nchunks / nthreads chunks of equal p + weight q, both
    rows the same. Not shared: chunks of equal p and chunks of equal q. One thread, or chunks
    that do not share out evenly: chunks of equal p in both rows."""
    n = len(row_start) - 1
    p = reference_pair_costs(row_start, touch, K.ROW_COST, K.TOUCH_COST)
    q = reference_integration_costs(rev_start, rev_k, touch, K)

    def cumulative(c):
        out = [0.0]
        for a in c:
            out.append(out[-1] + a)
        return out

    def cut(cum, lo, hi, pieces):
        cuts, i = [], lo
        for c in range(1, pieces):
            goal = cum[lo] + (cum[hi] - cum[lo]) * c / pieces
            while i < hi and cum[i] < goal:
                i += 1
            cuts.append(i)
        return cuts + [hi]

    P, Q = cumulative(p), cumulative(q)
    if nthreads <= 1 or nchunks % nthreads:
        return [[0] + cut(P, 0, n, nchunks)] * 2
    if not shared:
        return [[0] + cut(P, 0, n, nchunks), [0] + cut(Q, 0, n, nchunks)]
    best = None
    for lam in K._INT_WEIGHTS:
        C = cumulative([a + lam * b for a, b in zip(p, q)])
        runs = [0] + cut(C, 0, n, nthreads)
        t = max(P[b] - P[a] for a, b in zip(runs[:-1], runs[1:])) + max(
            Q[b] - Q[a] for a, b in zip(runs[:-1], runs[1:])
        )
        if best is None or t < best[0]:
            best = (t, C, runs)
    _, C, runs = best
    bounds = [0]
    for a, b in zip(runs[:-1], runs[1:]):
        bounds += cut(C, a, b, nchunks // nthreads)
    return [bounds, bounds]


def test_step_chunks_give_each_thread_its_grains_in_both_kernels():
    """The step's chunks on a list whose touching pairs crowd into the first grains: equal to
    the Python reference, shared or not; shared, each thread's run (the nchunks / nthreads
    consecutive chunks Numba gives it) has the modelled time (slowest pair run plus slowest
    integration run) of the best weight, no worse than the runs balanced for either kernel
    alone; not shared, each kernel's own balance; with one thread, or chunks that do not
    share out evenly, the pair kernel's chunks in both rows."""
    from femdem.dem import kernels as K
    from femdem.dem.neighbours import reverse_list

    rng = np.random.default_rng(5)
    n = 400
    counts = rng.integers(0, 5, n)  # (few pairs a grain: the integration's cost counts)
    row_start = np.zeros(n + 1, np.int64)
    row_start[1:] = np.cumsum(counts)
    m = int(row_start[-1])
    rows = np.repeat(np.arange(n), counts)
    nbr = np.minimum(rows + 1 + rng.integers(0, 40, m), n - 1).astype(np.int32)
    rev_start, rev_k = reverse_list(row_start, nbr, n, np.empty(m, np.int32))
    touch = (rng.random(m) < np.where(np.arange(m) < m // 4, 0.9, 0.05)).astype(np.uint8)

    def costs(row_start, rev_start, rev_k, touch):
        return (
            np.array(reference_pair_costs(row_start, touch, K.ROW_COST, K.TOUCH_COST)),
            np.array(reference_integration_costs(rev_start, rev_k, touch, K)),
        )

    p, q = costs(row_start, rev_start, rev_k, touch)
    np.testing.assert_allclose(np.diff(K.pair_costs(row_start, touch)), p, rtol=1e-12)
    np.testing.assert_allclose(np.diff(K.integration_costs(rev_start, rev_k, touch)), q, rtol=1e-12)

    def modelled(runs):
        return max(p[a:b].sum() for a, b in zip(runs[:-1], runs[1:])) + max(
            q[a:b].sum() for a, b in zip(runs[:-1], runs[1:])
        )

    for nthreads, nchunks in ((2, 8), (3, 12), (4, 4), (1, 8), (3, 8)):
        for shared in (True, False):
            both = K.step_chunks(row_start, touch, rev_start, rev_k, nchunks, nthreads, shared)
            assert both.tolist() == reference_step_chunks(
                row_start, rev_start, rev_k, touch, nchunks, nthreads, shared, K
            )
            assert (
                both.shape == (2, nchunks + 1)
                and np.all(both[:, 0] == 0)
                and np.all(both[:, -1] == n)
            )
            assert np.all(np.diff(both, axis=1) >= 0)
        if nthreads > 1 and nchunks % nthreads == 0:
            shared = K.step_chunks(row_start, touch, rev_start, rev_k, nchunks, nthreads, True)
            assert np.array_equal(shared[0], shared[1])
            runs = shared[0, :: nchunks // nthreads]
            for alone in (
                K.pair_chunks(row_start, touch, nthreads),
                (np.arange(nthreads + 1) * n) // nthreads,
            ):
                assert modelled(runs) <= modelled(alone) + 1e-9
            apart = K.step_chunks(row_start, touch, rev_start, rev_k, nchunks, nthreads, False)
            assert np.array_equal(apart[0], K.pair_chunks(row_start, touch, nchunks))
            # (each kernel its own balance: the integration's chunks no heavier than equal counts')
            heaviest = lambda b: max(q[a:c].sum() for a, c in zip(b[:-1], b[1:]))  # noqa: E731
            assert heaviest(apart[1]) <= heaviest(K.equal_chunks(n, nchunks))
    # a dense packing under a cloud of free grains (the box deck's collapse): the pair kernel's
    # own balance leaves the thread with the cloud most of the grains to integrate
    counts = np.r_[np.full(100, 4), np.zeros(3000, np.int64)]
    row_start = np.r_[0, np.cumsum(counts)].astype(np.int64)
    nbr = (np.repeat(np.arange(100), 4) + np.tile(np.arange(1, 5), 100)).astype(np.int32)
    rev_start, rev_k = reverse_list(row_start, nbr, counts.size, np.empty(nbr.size, np.int32))
    touch = np.ones(nbr.size, np.uint8)
    p, q = costs(row_start, rev_start, rev_k, touch)
    runs = K.step_chunks(row_start, touch, rev_start, rev_k, 8, 2, True)[0, ::4]
    optimum = min(modelled([0, b, counts.size]) for b in range(counts.size + 1))
    assert modelled(K.pair_chunks(row_start, touch, 2)) > 1.2 * optimum  # (the scene is as meant)
    assert modelled(runs) < 1.05 * optimum, "the weights tried must come near the best split"
    for nthreads, nchunks in ((1, 8), (3, 8)):
        for shared in (True, False):
            both = K.step_chunks(row_start, touch, rev_start, rev_k, nchunks, nthreads, shared)
            assert np.array_equal(both, [K.pair_chunks(row_start, touch, nchunks)] * 2)
    assert K.equal_chunks(10, 4).tolist() == [0, 2, 5, 7, 10]


# -----------------------------------------------------------------------------
# the soft-rock pair kernel
R = 50e-6
ROCK = SoftRock()


def _basis(n):
    sg = 1.0 if n[2] > 0 or (n[2] == 0 and (n[1] > 0 or (n[1] == 0 and n[0] >= 0))) else -1.0
    a = -1.0 / (sg + n[2])
    b = n[0] * n[1] * a
    return np.array([1 + sg * n[0] ** 2 * a, sg * b, -sg * n[0]]), np.array(
        [b, sg + n[1] ** 2 * a, -n[1]]
    )


def _turn(vec, n):
    """Project onto the plane normal to n, keeping the length."""
    t = vec - (vec @ n) * n
    old, new = np.linalg.norm(vec), np.linalg.norm(t)
    return t * (old / new) if old > 0 and new > 0 else t


def reference_pair_forces(law, x, v, w, r, inv_m, hist, dt, handover, ls=None):
    """Pure-Python twin of bonded_pair_forces for an all-pairs list (i < j); returns the
    (force on j, torque on i, torque on j) of each pair and updates ``hist``. ``ls``: the
    grains' length scales (a graded sample): a pair's u_c and g_a are the rock's times the
    mean of its two."""
    ls = np.ones(len(r)) if ls is None else ls
    out = {}
    n_p = len(r)
    k = 0
    for i in range(n_p):
        for j in range(i + 1, n_p):
            dvec = x[j] - x[i]
            d = np.linalg.norm(dvec)
            n = dvec / d
            delta = r[i] + r[j] - d
            ai, aj = r[i] - 0.5 * delta, r[j] - 0.5 * delta
            vr = v[j] - v[i] - np.cross(aj * w[j] + ai * w[i], n)
            vn = vr @ n
            vt = vr - vn * n
            M = np.zeros(3)
            s_ij = 0.5 * (ls[i] + ls[j])
            g_a = ROCK.g_a * s_ij
            p = law.params.copy()  # the unbonded contact with the pair's own g_a
            p[P_GA] = g_a
            if hist[k, H_BOND] == 1.0:
                bp = B.bond_params(
                    r[i],
                    r[j],
                    ROCK.E_bond,
                    ROCK.kappa_bond,
                    ROCK.sigma_t,
                    ROCK.sigma_c,
                    ROCK.cohesion,
                    ROCK.u_c * s_ij,
                    ROCK.theta_c,
                )
                # the update in the frame (t1, t2, n) of the contact (the kernel's is global):
                # the bond state's vectors turned onto the plane, then resolved on that frame
                t1, t2 = _basis(n)
                frame = np.array([t1, t2, n])
                s = hist[k, H_S : H_S + B.N_S].copy()
                s_before = s.copy()
                for vec in (B.S_V0, B.S_M0):
                    s[vec : vec + 3] = _turn(s[vec : vec + 3], n)
                for vec in (B.S_V0, B.S_M0, B.S_USP0, B.S_THP0):
                    s[vec : vec + 3] = frame @ s[vec : vec + 3]
                th = (w[j] - w[i]) * dt
                tht = th @ n
                thb = th - tht * n
                update = B.bond_update_authors if law.update == "authors" else B.bond_update
                res = update(bp, s, vn * dt, *(frame @ vt * dt), *(frame @ thb))
                Nf, V, Mb, D = res[0], np.array(res[1:4]), np.array(res[4:7]), res[7]
                for vec in (B.S_V0, B.S_M0, B.S_USP0, B.S_THP0):
                    s[vec : vec + 3] = frame.T @ s[vec : vec + 3]
                hist[k, H_S : H_S + B.N_S] = s
                ktw = bp[B.P_KS] * 0.5 * bp[B.P_RB] ** 2
                hist[k, H_T] += ktw * tht
                F = -Nf * n - frame.T @ V
                M = frame.T @ Mb + B.degradation(D) * hist[k, H_T] * n
                if (
                    handover == "damage" and D > 0.0
                ) or D > B.D_BREAK:  # the unbonded contact joins
                    off = 0.0
                    # from zero force at switch-on, lowered as the pair opens
                    if handover == "damage":
                        if s_before[B.S_D] == 0.0:
                            hist[k, H_OFF] = max(delta + g_a, 0.0)
                        off = hist[k, H_OFF] = max(min(hist[k, H_OFF], delta + g_a), 0.0)
                    fn, f0, f1, f2 = linear_pair_force(
                        p, r[i], r[j], inv_m[i], inv_m[j], delta - off, *n, vn, *vt, dt, hist, k
                    )[:4]
                    F = F + fn * n + np.array([f0, f1, f2])
                if D > B.D_BREAK:
                    hist[k, H_BOND] = -1.0
            else:
                off = hist[k, H_OFF]
                if off > 0:
                    off = hist[k, H_OFF] = max(min(off, delta + g_a), 0.0)
                fn, f0, f1, f2 = linear_pair_force(
                    p, r[i], r[j], inv_m[i], inv_m[j], delta - off, *n, vn, *vt, dt, hist, k
                )[:4]
                F = fn * n + np.array([f0, f1, f2])
            out[(i, j)] = (F, np.cross(ai * n, -F) + M, np.cross(-aj * n, F) - M)
            k += 1
    return out


def bonded_cluster(seed=3, length_scales=1.0):
    """Four grains on a perturbed tetrahedron (edge 2R), every pair in reach, to be bonded."""
    rng = np.random.default_rng(seed)
    x = 2 * R / math.sqrt(8) * np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
    x += rng.uniform(-0.05, 0.05, x.shape) * R
    n = len(x)
    r = R * rng.uniform(0.95, 1.05, n)
    p = Particles(x, r, density=ROCK.density, length_scales=length_scales)
    p.v[:] = rng.normal(size=(n, 3)) * 10.0  # m/s: past yield within a step or two
    p.w[:] = rng.normal(size=(n, 3)) * 1e5
    return p


@pytest.mark.parametrize(
    "handover,update,graded",
    [
        ("break", "closest-point", False),
        ("damage", "closest-point", False),
        ("damage", "authors", False),
        ("damage", "closest-point", True),
        ("break", "authors", True),
    ],
)
def test_kernel_equals_the_python_reference(handover, update, graded):
    """Three steps of the kernel on a bonded cluster (random velocities and spins, the
    bonds pushed into yield and damage) against the reference, pair by pair; graded, the
    four grains carry length scales 1, 1.3, 1.7 and 2."""
    ls = np.array([1.0, 1.3, 1.7, 2.0]) if graded else np.ones(4)
    p = bonded_cluster(length_scales=ls)
    sim = Simulation(
        p,
        BondDamageLaw(ROCK, lock_spins=False, handover=handover, update=update),
        dt=1e-8,
        reorder_every=0,
        allow_unstable_dt=True,
        blowup_factor=1e30,
    )
    n = p.n
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n)]
    assert sim.nbr.size == len(pairs)  # every pair is listed
    sim.install_bonds(np.array([p.ids[[a, b]] for a, b in pairs]))
    # every bond but nearly broken, so that the steps take some of them through the break
    sim.hist[:, H_S + B.S_KN] = -math.log(1.0 - 0.989)
    sim.hist[:, H_S + B.S_D] = 0.989
    hist = sim.hist.copy()
    order = {
        (i, int(sim.nbr[k])): k
        for i in range(n)
        for k in range(sim.row_start[i], sim.row_start[i + 1])
    }
    ref_hist = np.zeros_like(hist)
    for q, (a, b) in enumerate(pairs):
        ref_hist[q] = hist[order[(a, b)]]
    rng = np.random.default_rng(11)
    for _step in range(3):
        dt = 2e-8
        fi, ti, nci = sim.pair_forces(dt)
        ref = reference_pair_forces(
            sim.law, p.x, p.v, p.w, p.r, sim.inv_m, ref_hist, dt, handover, p.length_scale
        )
        row_f, row_t = np.zeros((n, 3)), np.zeros((n, 3))  # i's side, summed over its row
        for q, (a, b) in enumerate(pairs):
            k = order[(a, b)]
            F, Ti, Tj = ref[(a, b)]
            row_f[a] -= F
            row_t[a] += Ti
            scale = max(np.abs(F).max(), 1e-12)
            assert np.allclose(sim.cf[k, 0:3], F, rtol=1e-9, atol=1e-9 * scale)
            assert np.allclose(sim.cf[k, 3:6], Tj, rtol=1e-9, atol=1e-9 * scale * R)
            assert np.allclose(sim.hist[k], ref_hist[q], rtol=1e-9, atol=1e-12 * scale)
        scale = max(np.abs(row_f).max(), 1e-12)
        assert np.allclose(fi, row_f, rtol=1e-9, atol=1e-9 * scale)
        assert np.allclose(ti, row_t, rtol=1e-9, atol=1e-9 * scale * R)
        assert nci.tolist() == [
            int(sim.touch[sim.row_start[i] : sim.row_start[i + 1]].sum()) for i in range(n)
        ]
        # move the grains by hand so that the normals turn
        p.x += p.v * dt
        p.v += rng.normal(size=p.v.shape) * 5.0
    assert (sim.hist[:, H_BOND] == 1.0).any()  # intact bonds (damaged further)
    assert (sim.hist[:, H_BOND] == -1.0).any()  # and handovers to the unbonded contact


def reference_gather_sides(i0, i1, row_start, nbr, touch, cf):
    """Pure-Python twin of kernels.gather_sides: for particles i0..i1-1, the sum of j's side of
    every touching entry where they are j, and the count."""
    out = np.zeros((i1 - i0, 7))
    for i in range(len(row_start) - 1):
        for k in range(row_start[i], row_start[i + 1]):
            j = nbr[k]
            if i0 <= j < i1 and touch[k]:
                out[j - i0, :6] += cf[k]
                out[j - i0, 6] += 1
    return out


def test_gather_sides_equals_the_python_reference():
    from femdem.dem import kernels as K
    from femdem.dem.neighbours import build_list

    rng = np.random.default_rng(2)
    x = rng.uniform(0, 1e-2, (300, 3))
    row_start, nbr, rev_start, rev_k = build_list(x, np.full(300, 6e-4), 0.0)
    touch = (rng.uniform(size=nbr.size) < 0.7).astype(np.uint8)
    cf = rng.normal(size=(nbr.size, 6))
    out = np.zeros((100, 7))
    K.gather_sides(200, 300, rev_start, rev_k, touch, cf, out)
    ref = reference_gather_sides(200, 300, row_start, nbr, touch, cf)
    assert out[:, 6].sum() > 50
    np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12)


def reference_tangential_spring(s_old, kt, c_t, mu_fn, vt, n, dt):
    """The tangential spring in plain Python: (force on j, new spring, dissipated, stored),
    the dissipation from the general energy sum (work taken less the stored energy's change)
    plus the dashpot's."""
    s = rotate(np.asarray(s_old, float), n)
    du = vt * dt
    t = s - kt * du
    f = t - c_t * vt
    if np.linalg.norm(f) > mu_fn:
        f = f * mu_fn / np.linalg.norm(f)
        t = f + c_t * vt
    taken = -0.5 * np.dot(s + t, du)
    d_spring = taken - 0.5 * (np.dot(t, t) - np.dot(s, s)) / kt
    return f, t, d_spring - np.dot(f - t, du), 0.5 * np.dot(t, t) / kt


@pytest.mark.parametrize("mu_fn", [1e3, 2e-3], ids=["sticks", "slips"])
def test_tangential_spring_matches_python_reference(mu_fn):
    """Sticking, the spring books the dashpot's dissipation only (the general sum is zero to
    roundoff); slipping, the slip's too; the stored energy is |t|^2 / 2 kt."""
    from femdem.dem.laws.base import tangential_spring

    rng = np.random.default_rng(11)
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    s_old = rng.normal(size=3) * 1e-2
    vt = rng.normal(size=3)
    vt -= np.dot(vt, n) * n
    kt, c_t, dt = 2e3, 1e-3, 1e-6
    hist = np.zeros((1, 3))
    hist[0] = s_old
    f0, f1, f2, d, stored = tangential_spring(hist, 0, kt, c_t, mu_fn, *vt, *n, dt)
    f, t, d_ref, stored_ref = reference_tangential_spring(s_old, kt, c_t, mu_fn, vt, n, dt)
    np.testing.assert_allclose([f0, f1, f2], f, rtol=1e-12)
    np.testing.assert_allclose(hist[0], t, rtol=1e-12)
    assert stored == pytest.approx(stored_ref, rel=1e-12)
    scale = abs(np.dot(t, vt * dt)) + 1e-300  # the spring's work in the step
    assert d == pytest.approx(d_ref, rel=0, abs=1e-10 * scale)
    if mu_fn > 1.0:  # sticking: the dashpot's c_t |vt|^2 dt, and nothing else
        assert d == pytest.approx(-np.dot(f - t, vt * dt), rel=1e-14)
    else:
        assert d - (-np.dot(f - t, vt * dt)) > 1e-3 * scale


def test_the_ghost_shell_kernels_equal_numpys_fancy_indexing():
    """kernels.pack_rows / unpack_rows / add_rows (the ghost shell's per-step copies) against
    the numpy they replace, bit for bit."""
    from femdem.dem import kernels as K

    rng = np.random.default_rng(4)
    n, g = 300, 40
    x, v, w = (rng.normal(size=(n + g, 3)) for _ in range(3))
    rows = np.sort(rng.choice(n, 50, replace=False))
    pack = np.empty((rows.size, 9))
    K.pack_rows(rows, x, v, w, pack)
    assert np.array_equal(pack, np.hstack([x[rows], v[rows], w[rows]]))
    moved = rng.normal(size=(g, 9))
    K.unpack_rows(moved, n, x, v, w)
    assert np.array_equal(np.hstack([x[n:], v[n:], w[n:]]), moved)
    f, t = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    nc = rng.integers(0, 9, n).astype(np.int32)
    back = np.hstack([rng.normal(size=(rows.size, 6)), rng.integers(0, 5, (rows.size, 1))])
    f1, t1, nc1 = f.copy(), t.copy(), nc.copy()
    f1[rows] += back[:, 0:3]
    t1[rows] += back[:, 3:6]
    nc1[rows] += back[:, 6].astype(np.int32)
    K.add_rows(rows, back, f, t, nc)
    assert np.array_equal(f, f1) and np.array_equal(t, t1) and np.array_equal(nc, nc1)
