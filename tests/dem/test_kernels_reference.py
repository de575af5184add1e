"""The Numba step against a plain-Python reference of the same equations (linear law with
dashpots and friction, one floor, gravity, local damping), on a small frictional scene."""

import numpy as np

from femdem.dem import LinearLaw, Particles, Plane, Simulation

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
    p = Particles(x, r, density=2500.0, velocities=rng.normal(0, 0.05, (n, 3)), spins=rng.normal(0, 20, (n, 3)))
    law = LinearLaw(kn=KN, ks=KS, mu=MU, gamma_n=GN, gamma_t=GT)
    sim = Simulation(p, law, [Plane([0, 0, 0], [0, 0, 1])], gravity=tuple(G), dt=2e-6, local_damping=ALPHA,
                     initial_wall_overlap=1.0)
    sim.run(5)  # build up tangential springs
    P = sim.p
    springs = {}
    for i in range(P.n):
        for k in range(sim.row_start[i], sim.row_start[i + 1]):
            if sim.touch[k]:
                springs[(i, int(sim.nbr[k]))] = sim.hist[k].copy()
    wall_springs = {i: sim.whist[0, i].copy() for i in range(P.n) if sim.whist[0, i].any()}
    assert sum(np.linalg.norm(s) > 0 for s in springs.values()) >= 5, "the scene needs loaded springs"
    ref = reference_step(P.x.copy(), P.v.copy(), P.w.copy(), P.r, P.m, P.inertia, springs, wall_springs, sim.dt)
    sim.step()
    scale_v = np.abs(ref[1]).max()
    np.testing.assert_allclose(P.x, ref[0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(P.v, ref[1], rtol=0, atol=1e-11 * scale_v)
    np.testing.assert_allclose(P.w, ref[2], rtol=0, atol=1e-11 * np.abs(ref[2]).max())


def reference_pair_chunks(row_start, touch, nchunks, touch_cost):
    """Chunk bounds of equal pair-kernel work in plain Python: particle i costs 1 + its
    listed pairs + touch_cost per touching one; bound c is the first particle whose
    cumulative cost (work before it) reaches c/nchunks of the total."""
    n = len(row_start) - 1
    cum = [0.0]
    for i in range(n):
        row = range(row_start[i], row_start[i + 1])
        cum.append(cum[-1] + 1 + len(row) + touch_cost * sum(1 for k in row if touch[k]))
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
    cost = np.array([1 + counts[i] + K.TOUCH_COST * touch[row_start[i]:row_start[i + 1]].sum() for i in range(n)])
    for nchunks in (1, 3, 8, 40):
        bounds = K.pair_chunks(row_start, touch, nchunks)
        assert bounds.tolist() == reference_pair_chunks(row_start, touch, nchunks, K.TOUCH_COST)
        assert bounds[0] == 0 and bounds[-1] == n and np.all(np.diff(bounds) >= 0)
        per_chunk = np.array([cost[a:b].sum() for a, b in zip(bounds[:-1], bounds[1:])])
        assert per_chunk.max() <= cost.sum() / nchunks + cost.max() + 1e-9
    balanced = K.pair_chunks(row_start, touch, 8)
    even = np.linspace(0, n, 9).astype(int)
    heaviest = lambda b: max(cost[i:j].sum() for i, j in zip(b[:-1], b[1:]))  # noqa: E731
    assert heaviest(balanced) < 0.7 * heaviest(even), "balanced chunks must beat equal particle counts here"
