"""The contact-law contract: the same checks over every law, through the kernel each law
declares (``law.pair_kernel``) and the Simulation that knows nothing law-specific.

Each law appears as it is used: the linear law, Hertz-Mindlin, the soft-rock law on pairs
left unbonded (its linear contact with far field) and on bonded pairs. The checks: a normal
load-unload cycle gives back the work put in; a tangential cycle dissipates nothing while it
sticks, and only by slip (never above the Coulomb cap) when it slides; a rigid rotation of
the whole scene rotates the answer; a pair stored as (j, i) with its history flipped gives
the same forces, torques and history as (i, j); the energy ledger closes on a scene with
walls.
"""

import numpy as np
import pytest

from femdem.dem import (
    DRIVEN,
    BondDamageLaw,
    HertzMindlinLaw,
    LinearLaw,
    Particles,
    Plane,
    Simulation,
)
from femdem.dem import kernels as K
from femdem.dem.laws.linear import P_GA
from femdem.dem.softrock import SoftRock

R = 50e-6
ROCK = SoftRock()
LAWS = {
    "linear": (lambda: LinearLaw(E_mod=ROCK.E_mod, kappa=1.5, mu=0.5), False),
    "hertz": (lambda: HertzMindlinLaw(E=1e9, nu=0.25, mu=0.5), False),
    "softrock_unbonded": (lambda: BondDamageLaw(ROCK, lock_spins=False), False),
    "softrock_bonded": (lambda: BondDamageLaw(ROCK, lock_spins=False), True),
    "softrock_bonded_authors": (
        lambda: BondDamageLaw(ROCK, lock_spins=False, update="authors"),
        True,
    ),
}


@pytest.fixture(params=list(LAWS))
def case(request):
    make, bonded = LAWS[request.param]
    return request.param, make, bonded


def onset_gap(law, bonded):
    """The surface gap (m) at which the pair starts to carry force: the far-field gap g_a of
    the linear layout (which the soft rock's starts with), 0 for Hertz and for a bond."""
    if bonded or isinstance(law, HertzMindlinLaw):
        return 0.0
    return float(law.params[P_GA])


def friction(law):
    if isinstance(law, HertzMindlinLaw):
        return law.mu
    return float(law.params[3])  # LinearLaw layout, which BondDamageLaw's starts with


def two_grains(make, bonded, gap):
    """A heavy free grain i at the origin and a driven grain j at surface gap ``gap`` on x."""
    x = np.array([[0.0, 0, 0], [2 * R + gap, 0, 0]])
    law = make()
    # the step of two free grains (the heavy one below would allow a far longer one)
    dt = 0.2 * Simulation(Particles(x, R, density=ROCK.density), law, parallel=False).dt_stable
    p = Particles(x, R, density=ROCK.density, flags=np.array([0, DRIVEN], np.uint8))
    p.m[0] *= 1e12  # i does not move (it must stay free: two immovable grains have no force)
    p.inertia[0] *= 1e12
    sim = Simulation(p, law, dt=dt, parallel=False)
    if bonded:
        sim.install_bonds([[0, 1]])
    return p, law, sim


def drive(p, sim, v, steps, each=None):
    """Move j at velocity v (m/s) for ``steps`` steps; ``each(sim, j)`` after every step."""
    j = p.index_of([1])[0]
    for _ in range(steps):
        p.v[j] = v
        sim.step()
        if each is not None:
            each(sim, j)


def pair_force_on_j(sim, j):
    """The force on j (N) at the last step (zero once the pair stopped touching) and the
    unit normal from i to j when it was computed (before the step's move)."""
    i = 1 - j
    p = sim.p
    d = (p.x[j] - sim.dt * p.v[j]) - (p.x[i] - sim.dt * p.v[i])
    F = np.zeros(3)
    if sim.touch[0]:  # the only listed pair
        F = sim.cf[0, 0:3] if sim.nbr[0] == j else -sim.cf[0, 0:3]
    return F, d / np.linalg.norm(d)


def collide(make, bonded, safety, v0=0.05):
    """Grain j, free, thrown at a heavy grain i from just beyond the onset of their force;
    stepped until it has left (an unbonded pair) or for 4,000 steps (a bond holds it).
    Returns (j's velocity after / v0, the ledger, j's initial kinetic energy, peak strain)."""
    law = make()
    gap = onset_gap(law, bonded) + (0.0 if bonded else 1e-6 * R)
    x = np.array([[0.0, 0, 0], [2 * R + gap, 0, 0]])
    dt = safety * Simulation(Particles(x, R, density=ROCK.density), law, parallel=False).dt_stable
    p = Particles(x, R, density=ROCK.density)
    p.m[0] *= 1e12
    p.inertia[0] *= 1e12
    sim = Simulation(p, law, dt=dt, parallel=False)
    if bonded:
        sim.install_bonds([[0, 1]])
    j = p.index_of([1])[0]
    p.v[j] = (-v0, 0.0, 0.0)
    peak, touched = 0.0, False
    for k in range(200_000):
        sim.step()
        F, nrm = pair_force_on_j(sim, j)
        # (a soft-rock pair stays listed as touching within its reach)
        loaded = bool(np.any(F != 0.0))
        if not bonded:
            assert F @ nrm >= 0.0  # an unbonded contact only pushes
        peak = max(peak, sim.energy_balance()["strain"])
        touched |= loaded
        if (not bonded and touched and not loaded) or (bonded and k == 4000):
            break
    else:
        raise AssertionError("the grain did not come back")
    return p.v[j, 0] / v0, sim.energy_balance(), 0.5 * p.m[j] * v0**2, peak


def test_an_elastic_collision_gives_back_its_energy(case):
    """Without damping a collision dissipates nothing, and the energy the time stepping makes
    (at the switching on and off of the force, O(dt)) falls with the step: by at least four
    times when the step is four times shorter, to below 1e-3 of the kinetic energy; an
    unbonded grain comes back at the speed it came in with, to 1e-3."""
    name, make, bonded = case
    created = []
    for safety in (0.2, 0.05):
        ratio, bal, e0, peak = collide(make, bonded, safety)
        assert peak > 0.5 * e0  # it did load the pair
        assert abs(bal["dissipated"]) < 1e-12 * e0
        created.append(abs(bal["created"]) / e0)
    # (Hertz's force rises from zero with zero slope: its error is at the ledger's noise, 1e-6)
    assert created[1] < max(0.25 * created[0], 1e-5) and created[1] < 1e-3, created
    if not bonded:
        assert ratio == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize("amplitude", ["stick", "slip"])
def test_tangential_cycle_dissipates_only_by_slip(case, amplitude):
    name, make, bonded = case
    if bonded and amplitude == "slip":
        pytest.skip(
            "a bond does not slide: it yields, softens and breaks (test_bonded.py, "
            "test_bond_damage.py)"
        )
    law0 = make()
    p, law, sim = two_grains(make, bonded, onset_gap(law0, bonded) - (0.0 if bonded else 5e-3 * R))
    sim.step()  # the pre-loaded normal force
    mu = friction(law)
    a = 1e-5 * R if amplitude == "stick" else 5e-2 * R
    n = 300
    speed = a / (n * sim.dt)
    sim.reset_ledger()
    worst, peak = [0.0], [0.0]

    def watch(s, j):
        peak[0] = max(peak[0], s.energy_balance()["strain"])
        F, nrm = pair_force_on_j(s, j)
        fn = F @ nrm
        ft = np.linalg.norm(F - fn * nrm)
        if not bonded:
            assert fn > 0
            worst[0] = max(worst[0], ft / (mu * fn))

    for v in ((0, speed, 0), (0, -speed, 0), (0, -speed, 0), (0, speed, 0)):
        drive(p, sim, v, n, watch)
    # (the law's own books: a driven grain turned round between steps leaves the ledger's
    # trapezoid rule an error of F dv dt / 2, which is the driver's, not the law's)
    bal = sim.energy_balance()
    scale = peak[0]
    assert scale > 0
    if amplitude == "stick":
        assert abs(bal["dissipated"]) < 1e-9 * scale
        assert worst[0] < 1.0
    else:
        assert bal["dissipated"] > 0.1 * scale  # slip took energy
        assert worst[0] == pytest.approx(1.0, rel=1e-9)  # on the cap, never above it


def cluster(make, bonded, rotation=None, squeeze=False, seed=7):
    """Eight grains in a cube. Free: overlapping a little, with random velocities and spins
    (the same scene rotated by ``rotation``, a 3x3 matrix, when given). ``squeeze``: at rest,
    just beyond the onset of their forces, between a floor and a platen coming down at
    0.5 m/s, with local damping."""
    rng = np.random.default_rng(seed)
    law = make()
    spacing = 2 * R + onset_gap(law, bonded) + 0.01 * R if squeeze else 2 * R * 0.985
    g = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)], float) * spacing
    x = g + rng.normal(0, 0.002 * R, g.shape)
    v = np.zeros_like(x) if squeeze else rng.normal(0, 0.02, x.shape)
    w = np.zeros_like(x) if squeeze else rng.normal(0, 200.0, x.shape)
    r = R * rng.uniform(0.995, 1.0, 8) if squeeze else R * rng.uniform(0.98, 1.0, 8)
    if rotation is not None:
        x, v, w = x @ rotation.T, v @ rotation.T, w @ rotation.T
    p = Particles(x, r, density=ROCK.density, velocities=v)
    p.w[:] = w
    walls, opt = [], {}
    if squeeze:
        lo, hi = x[:, 2].min() - R, x[:, 2].max() + R
        walls = [Plane([0, 0, lo], [0, 0, 1]), Plane([0, 0, hi], [0, 0, -1], velocity=(0, 0, -0.5))]
        opt = {"local_damping": 0.2}
    sim = Simulation(p, law, walls, safety=0.3, parallel=False, **opt)
    if bonded:
        d = np.linalg.norm(x[:, None] - x[None], axis=2)
        sim.install_bonds(np.argwhere(np.triu(d < 2.1 * R, 1)))
    return sim


def by_id(sim, field):
    return getattr(sim.p, field)[np.argsort(sim.p.ids)]


def test_a_rigid_rotation_rotates_the_answer(case):
    name, make, bonded = case
    Q, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))
    if np.linalg.det(Q) < 0:
        Q[:, 0] *= -1
    a, b = cluster(make, bonded), cluster(make, bonded, rotation=Q)
    x0 = by_id(a, "x").copy()
    touching = {id(a): [], id(b): []}

    def count(sim):
        touching[id(sim)].append(sim.contact_count())

    a.run(300, callback=count, every=1)
    b.run(300, callback=count, every=1)
    assert max(touching[id(a)]) > 0 and touching[id(a)] == touching[id(b)]
    moved = np.abs(by_id(a, "x") - x0).max()
    assert moved > 1e-3 * R
    for f, scale in (
        ("x", moved),
        ("v", np.abs(by_id(a, "v")).max()),
        ("w", np.abs(by_id(a, "w")).max()),
    ):
        assert np.abs(by_id(b, f) - by_id(a, f) @ Q.T).max() < 1e-8 * scale, f
    ea, eb = a.energy_balance(), b.energy_balance()
    assert eb["strain"] == pytest.approx(ea["strain"], rel=1e-8)
    assert eb["dissipated"] == pytest.approx(ea["dissipated"], rel=1e-8, abs=1e-12 * ea["energy"])


def test_history_when_i_and_j_swap(case):
    """One kernel call on the pair stored as (i, j) and on the same pair stored as (j, i)
    with its history multiplied by the law's history_flip: the force on the other grain is
    the opposite, the torques trade places, the new history is the flipped one, the energies
    are the same."""
    name, make, bonded = case
    law0 = make()
    p, law, sim = two_grains(make, bonded, onset_gap(law0, bonded) - 4e-3 * R)
    j = p.index_of([1])[0]
    for _k in range(40):  # a history with a tangential spring and a bond state
        p.v[j] = (-1e-3, 2e-3, 0.5e-3)
        p.w[j] = (30.0, -20.0, 10.0)
        sim.step()
    assert sim.nbr.size == 1 and np.abs(sim.hist).max() > 0
    kernel = law.pair_kernel(False)
    flip = np.asarray(law.history_flip, float)
    rng = np.random.default_rng(3)
    x = p.x.copy()
    v, w = p.v + rng.normal(0, 1e-3, (2, 3)), p.w + rng.normal(0, 50.0, (2, 3))
    r, inv_m, share = p.r.copy(), 1.0 / p.m, np.ones(2)
    ls = np.array([1.0, 1.5])  # a graded pair: the mixing rule is symmetric too
    results = []
    for order in ((0, 1), (1, 0)):
        o = np.array(order)
        row_start = np.array([0, 1, 1], np.int64)
        nbr = np.array([1], np.int32)
        hist = sim.hist.copy() * (flip if order == (1, 0) else 1.0)
        touch, cf = sim.touch.copy(), np.zeros((1, K.N_CF))
        fi, ti, nci = np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(2, np.int32)
        events, out = np.zeros(1, np.uint8), np.zeros((1, K.N_OUT))
        kernel(
            law.params,
            x[o].copy(),
            v[o].copy(),
            w[o].copy(),
            r[o].copy(),
            inv_m[o].copy(),
            share,
            ls[o].copy(),
            row_start,
            nbr,
            hist,
            touch,
            cf,
            fi,
            ti,
            nci,
            events,
            sim.reach,
            sim.dt,
            np.array([0, 2], np.int64),
            out,
        )
        # (force, torque) on the row's owner, then on the other grain
        results.append((np.concatenate([fi[0], ti[0], cf[0]]), hist[0].copy(), out[0].copy()))
        assert nci.tolist() == [1, 0]
    (cf_a, h_a, o_a), (cf_b, h_b, o_b) = results
    s = max(np.abs(cf_a).max(), 1e-30)
    assert np.abs(cf_a[0:3]).max() > 0
    np.testing.assert_allclose(cf_a[0:3], -cf_a[6:9], rtol=0, atol=1e-12 * s)  # Newton's third law
    np.testing.assert_allclose(cf_b[0:6], cf_a[6:12], rtol=0, atol=1e-12 * s)
    np.testing.assert_allclose(cf_b[6:12], cf_a[0:6], rtol=0, atol=1e-12 * s)
    np.testing.assert_allclose(h_b, flip * h_a, rtol=0, atol=1e-12 * max(np.abs(h_a).max(), 1e-300))
    np.testing.assert_allclose(o_b, o_a, rtol=1e-12, atol=1e-30)


def test_the_ledger_closes_with_walls(case):
    """The cluster squeezed by a platen through a third of a radius, with local damping:
    every joule accounted for to the ledger's quadrature (test_energy.py: O(1/steps^2))."""
    name, make, bonded = case
    sim = cluster(make, bonded, squeeze=True)
    sim.run(int(0.3 * R / 0.5 / sim.dt))
    bal = sim.energy_balance()
    assert sim.contact_count() > 0 and bal["work_walls"] > 0 and bal["dissipated"] > 0
    assert abs(bal["relative_error"]) < 1e-4


def test_declared_output_slots_are_the_only_ones_filled(case):
    """A law fills the output slots it declares and leaves the others zero."""
    name, make, bonded = case
    sim = cluster(make, bonded)
    sim.pair_forces(sim.dt)
    out = np.abs(sim._pair_out).sum(axis=0)
    declared = {K.OUTPUT_SLOTS[s] for s in sim.law.output_slots}
    assert set(K.OUTPUT_SLOTS) >= set(sim.law.output_slots)
    assert all(out[q] == 0.0 for q in range(K.N_OUT) if q not in declared)
    assert out[K.O_ACTIVE] > 0 and out[K.O_STRAIN] > 0


def test_a_simulation_no_longer_used_is_freed_at_once(case):
    """No reference cycle through the law's state: dropping the last reference to a
    Simulation frees its arrays without waiting for Python's cyclic collector (a cycle kept
    every dropped scene of a study in memory until the collector happened to run)."""
    import gc
    import weakref

    name, make, bonded = case
    cluster(make, bonded).run(3)  # (the first scene's compilation keeps frames alive)
    gc.collect()
    sim = cluster(make, bonded)
    sim.run(3)
    ref = weakref.ref(sim)
    gc.disable()
    try:
        del sim
        assert ref() is None
    finally:
        gc.enable()
