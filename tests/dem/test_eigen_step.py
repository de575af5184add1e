"""The eigenvalue step bound (femdem.dem.eigen_step): its operator against a dense NumPy
assembly of the same springs, its eigenvalue against two grains' analytical frequencies and
against a dense solver, and the hard scenes of test_stability.py stepped with it."""

import math

import numpy as np
import pytest
from stepping_scenes import falling_grains, settled_column

from femdem.dem import BondDamageLaw, LinearLaw, Particles, Plane, Simulation
from femdem.dem import eigen_step as EIG
from femdem.dem.softrock import SoftRock
from femdem.errors import InputError, InstabilityError


def bonded_lattice(n=3, seed=0, **options):
    """n^3 grains of the soft rock's size on a jittered cubic lattice, every touching pair
    bonded, on a floor and against a side wall."""
    rock = SoftRock()
    rng = np.random.default_rng(seed)
    d = 1e-4
    g = np.arange(n) * d
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) + rng.uniform(
        -2e-6, 2e-6, (n**3, 3)
    )
    r = 0.5 * d * rng.uniform(0.97, 1.03, n**3)
    walls = [Plane([0, 0, -0.5 * d], [0, 0, 1]), Plane([-0.5 * d, 0, 0], [1, 0, 0])]
    sim = Simulation(
        Particles(x, r, density=rock.density),
        BondDamageLaw(rock),
        walls,
        dt=1e-10,
        initial_wall_overlap=1.0,
        **options,
    )
    i, j = np.triu_indices(n**3, 1)
    gap = np.linalg.norm(x[i] - x[j], axis=1) - r[i] - r[j]
    near = gap < 0.2 * d
    sim.install_bonds(np.c_[i[near], j[near]])
    return sim


def cross(n):
    return np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])


def reference_matrix(sim):
    """M^-1/2 K M^-1/2 assembled in NumPy from the pair formula (the module doc): per pair
    the 12 x 12 block B^T K_c B of the contact points' relative displacement plus the spin
    springs on the relative rotation, per wall the grain's own 6 x 6 block."""
    p, law = sim.p, sim.law
    n = p.n
    K = np.zeros((6 * n, 6 * n))
    springs = getattr(law, "pair_springs", None)
    rows = np.repeat(np.arange(n), np.diff(sim.row_start))
    for i, j in zip(rows, sim.nbr):
        d = p.x[j] - p.x[i]
        dist = np.linalg.norm(d)
        delta = p.r[i] + p.r[j] - dist
        if delta <= -(sim.reach + sim.skin):
            continue
        nn = d / dist
        if springs is not None:
            kn, kt, kb, ktw = springs(law.params, p.r[i], p.r[j], delta)
        else:
            (kn, kt), kb, ktw = law.pair_stiffness(law.params, p.r[i], p.r[j], delta), 0.0, 0.0
        P = np.outer(nn, nn)
        Kc = kn * P + kt * (np.eye(3) - P)
        Kr = ktw * P + kb * (np.eye(3) - P)
        B = np.zeros((3, 12))  # delta from (u_i, theta_i, u_j, theta_j)
        B[:, 0:3], B[:, 3:6], B[:, 6:9], B[:, 9:12] = (
            -np.eye(3),
            p.r[i] * cross(nn),
            np.eye(3),
            p.r[j] * cross(nn),
        )
        R = np.zeros((3, 12))  # the relative rotation
        R[:, 3:6], R[:, 9:12] = -np.eye(3), np.eye(3)
        block = B.T @ Kc @ B + R.T @ Kr @ R
        idx = np.r_[6 * i : 6 * i + 6, 6 * j : 6 * j + 6]
        K[np.ix_(idx, idx)] += block
    g, v = sim.wall_geometry()
    for wi, wall in enumerate(sim.walls):
        for i in range(n):
            dist = float(wall.signed_distance(p.x[i : i + 1])[0])
            delta = p.r[i] - dist + wall.gap
            if delta <= -sim.skin:
                continue
            nn = -wall.normal
            kn, kt = law.pair_stiffness(sim.wparams[wi], p.r[i], -1.0, delta)
            P = np.outer(nn, nn)
            Kc = kn * P + kt * (np.eye(3) - P)
            B = np.zeros((3, 6))
            B[:, 0:3], B[:, 3:6] = -np.eye(3), p.r[i] * cross(nn)
            K[6 * i : 6 * i + 6, 6 * i : 6 * i + 6] += B.T @ Kc @ B
    s = np.sqrt(
        np.c_[np.repeat(p.inv_mass()[:, None], 3, 1), np.repeat(p.inv_inertia()[:, None], 3, 1)]
    ).ravel()
    return s[:, None] * K * s[None, :]


def operator_matrix(sim):
    """The compiled operator applied to each unit vector: its dense matrix."""
    p = sim.p
    g, v = sim.wall_geometry()
    apply = EIG.network_operator(sim.law)
    args = (
        sim.law.params,
        sim.wparams,
        sim.wkind,
        g,
        v,
        p.x,
        p.r,
        np.sqrt(p.inv_mass()),
        np.sqrt(p.inv_inertia()),
        p.share,
        sim.row_start,
        sim.nbr,
        sim.reach + sim.skin,
        sim.skin,
        p.n,
    )
    A = np.zeros((6 * p.n, 6 * p.n))
    X, Y = np.zeros((p.n, 6)), np.zeros((p.n, 6))
    for c in range(6 * p.n):
        X[:] = 0.0
        X.flat[c] = 1.0
        apply(*args, X, Y)
        A[:, c] = Y.ravel()
    return A


@pytest.mark.parametrize("scene", ["bonded", "linear"])
def test_operator_equals_the_dense_reference_and_its_top_eigenvalue_is_found(scene):
    sim = bonded_lattice() if scene == "bonded" else settled_column(n_side=3, layers=3)
    if scene == "bonded":
        sim.p.v[:] = 0.0
        sim.lock_spins(np.array([0]))  # a locked spin drops out of the operator
    A, ref = operator_matrix(sim), reference_matrix(sim)
    assert np.abs(ref).max() > 0
    assert np.abs(A - ref).max() < 1e-12 * np.abs(ref).max()
    top = float(np.linalg.eigvalsh(0.5 * (ref + ref.T)).max())
    lam = sim.network_eigenvalue(margin=0.0)
    # the Rayleigh quotient approaches from below; the margin covers what 40 iterations leave
    assert 0.9 * top < lam <= top * (1 + 1e-12)
    assert sim.network_eigenvalue() == pytest.approx(lam * (1 + EIG.MARGIN), rel=1e-14)


def test_two_grains_have_the_analytical_frequencies():
    """Two equal spheres touching (linear law, kt = kn / kappa): the normal mode's lambda is
    2 kn / m, the sliding one kt (2 / m + 2 r^2 / I) = 7 kt / m; the top is the larger."""
    r, rho, kn, kappa = 1e-3, 2500.0, 1e4, 1.2
    p = Particles(np.array([[0.0, 0, 0], [2 * r, 0, 0]]), r, density=rho)
    sim = Simulation(p, LinearLaw(kn=kn, kappa=kappa, mu=0.5), dt=1e-6, step_bound="eigen")
    m = p.m[0]
    expect = max(2 * kn / m, 7 * kn / kappa / m)
    assert sim.network_eigenvalue(iterations=200, margin=0.0) == pytest.approx(expect, rel=1e-9)
    assert sim.dt_stable == pytest.approx(2.0 / math.sqrt(expect * (1 + EIG.MARGIN)), rel=1e-6)


def test_eigen_step_is_larger_than_gershgorins_on_a_packing_and_still_stable():
    """The bonded lattice: the eigenvalue bound allows a larger step than Gershgorin's, and
    0.9 of it stays bounded with the ledger closed over 4,000 steps."""
    probe = bonded_lattice()
    eig = bonded_lattice(step_bound="eigen")
    assert eig.dt_stable > 1.3 * probe.dt_stable
    eig.set_dt(0.9 * eig.dt_stable)
    eig.p.v[:] = np.random.default_rng(1).normal(0.0, 1e-3, (eig.p.n, 3))
    eig.reset_ledger()
    eig.run(4000)
    bal = eig.energy_balance()
    assert np.isfinite(eig.p.x).all() and abs(bal["created"]) < 0.01 * bal["scale"], bal


def test_hard_scenes_with_the_eigen_step():
    """test_stability's scenes: a settled column at 0.9 of the eigen step stays bounded, four
    times it blows up and is stopped before NaNs, and the falling heap's automatic step
    follows the stiffening network with its books closed."""
    probe = settled_column(step_bound="eigen")
    assert probe.dt_stable > settled_column().dt_stable
    sim = settled_column(dt=0.9 * probe.dt_stable, step_bound="eigen")
    sim.run(10_000)
    bal = sim.energy_balance()
    assert np.isfinite(sim.p.x).all() and bal["created"] < 0.02 * bal["scale"], bal
    wild = settled_column(dt=4.0 * probe.dt_stable, allow_unstable_dt=True, step_bound="eigen")
    with pytest.raises(InstabilityError, match="blow-up|non-finite"):
        wild.run(20_000)
    assert np.isfinite(wild.p.x).all()

    def fall(bound, safety):
        sim = falling_grains(dt="auto", local_damping=0.7, safety=safety, step_bound=bound)
        steps = []
        while sim.time < 0.08:
            sim.run(2000)
            steps.append(sim.dt)
        bal = sim.energy_balance()
        assert sim.contact_count() > 5 and sim.dt_changes >= 3
        return abs(bal["created"]) / bal["scale"], float(np.median(steps))

    err, dt = fall("eigen", 0.8)
    err_half, _ = fall("eigen", 0.4)
    err_g, dt_g = fall("gershgorin", 0.8)
    # larger steps, and the books close to the scheme's own first order in the step (the
    # impacts' leapfrog error: measured 2.4e-3 at a median step 1.3x Gershgorin's, whose
    # fall closes to 1.3e-3): halving the safety halves the error, and the error per unit
    # step stays that of the Gershgorin step's fall
    assert dt > 1.2 * dt_g
    assert err_half < 0.6 * err and err / dt < 1.5 * err_g / dt_g, (err, dt, err_g, dt_g)


def test_a_bad_step_bound_is_named():
    with pytest.raises(InputError, match="'step_bound' must be 'gershgorin' or 'eigen'"):
        settled_column(step_bound="exact")
