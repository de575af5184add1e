"""The soft-rock law in the pair kernel (femdem/dem/softrock/law.py): the Numba kernel against
a pure-Python reference on a random bonded cluster, the elastic stiffness of each bond mode
through the kinematics (stretch, shear, bending, twist), a tension break with its event,
spin locking, history carried through list rebuilds and reordering, and the energy ledger
of a bonded sample crushed past failure."""

import math

import numpy as np
import pytest

from femdem.dem import DRIVEN, SPIN_LOCKED, BondDamageLaw, Particles, Plane, Simulation
from femdem.dem.softrock import SoftRock
from femdem.dem.softrock import bond as B
from femdem.dem.softrock.law import H_BOND, H_M, H_OFF, H_S, H_T, H_V, _linear_pair_force
from femdem.errors import InputError

R = 50e-6
ROCK = SoftRock()


# ----------------------------------------------------------------------------- reference
def _basis(n):
    sg = 1.0 if n[2] >= 0 else -1.0
    a = -1.0 / (sg + n[2])
    b = n[0] * n[1] * a
    return np.array([1 + sg * n[0] ** 2 * a, sg * b, -sg * n[0]]), np.array([b, sg + n[1] ** 2 * a, -n[1]])


def _turn(vec, n):
    """Project onto the plane normal to n, keeping the length."""
    t = vec - (vec @ n) * n
    old, new = np.linalg.norm(vec), np.linalg.norm(t)
    return t * (old / new) if old > 0 and new > 0 else t


def reference_pair_forces(law, x, v, w, r, inv_m, hist, dt, handover):
    """Pure-Python twin of bonded_pair_forces for an all-pairs list (i < j); returns the
    (force on j, torque on i, torque on j) of each pair and updates ``hist``."""
    p = law.params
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
            if hist[k, H_BOND] == 1.0:
                bp = B.bond_params(r[i], r[j], ROCK.E_bond, ROCK.kappa_bond, ROCK.sigma_t, ROCK.sigma_c,
                                   ROCK.cohesion, ROCK.u_c, ROCK.theta_c)
                t1, t2 = _basis(n)
                V = _turn(hist[k, H_V:H_V + 3], n)
                Q = _turn(hist[k, H_M:H_M + 3], n)
                s = hist[k, H_S:H_S + B.N_S].copy()
                s_before = s.copy()
                s[B.S_V0], s[B.S_V1], s[B.S_M0], s[B.S_M1] = V @ t1, V @ t2, Q @ t1, Q @ t2
                th = (w[j] - w[i]) * dt
                tht = th @ n
                thb = th - tht * n
                res = B.bond_update(bp, s, vn * dt, vt @ t1 * dt, vt @ t2 * dt, thb @ t1, thb @ t2)
                Nf, Va, Vb, Ma, Mb, D = res[:6]
                hist[k, H_S:H_S + B.N_S] = s
                hist[k, H_V:H_V + 3] = s[B.S_V0] * t1 + s[B.S_V1] * t2
                hist[k, H_M:H_M + 3] = s[B.S_M0] * t1 + s[B.S_M1] * t2
                ktw = bp[B.P_KS] * 0.5 * bp[B.P_RB] ** 2
                hist[k, H_T] += ktw * tht
                F = -Nf * n - (Va * t1 + Vb * t2)
                M = Ma * t1 + Mb * t2 + B.degradation(D) * hist[k, H_T] * n
                if (handover == "damage" and D > 0.0) or D > B.D_BREAK:   # the unbonded contact joins
                    off = 0.0
                    if handover == "damage":   # from zero force at switch-on, lowered as the pair opens
                        if s_before[B.S_D] == 0.0:
                            hist[k, H_OFF] = max(delta + ROCK.g_a, 0.0)
                        off = hist[k, H_OFF] = max(min(hist[k, H_OFF], delta + ROCK.g_a), 0.0)
                    fn, f0, f1, f2 = _linear_pair_force(p, r[i], r[j], inv_m[i], inv_m[j], delta - off, *n, vn, *vt,
                                                        dt, hist, k)[:4]
                    F = F + fn * n + np.array([f0, f1, f2])
                if D > B.D_BREAK:
                    hist[k, H_BOND] = -1.0
            else:
                off = hist[k, H_OFF]
                if off > 0:
                    off = hist[k, H_OFF] = max(min(off, delta + ROCK.g_a), 0.0)
                fn, f0, f1, f2 = _linear_pair_force(p, r[i], r[j], inv_m[i], inv_m[j], delta - off, *n, vn, *vt, dt,
                                                    hist, k)[:4]
                F = fn * n + np.array([f0, f1, f2])
            out[(i, j)] = (F, np.cross(ai * n, -F) + M, np.cross(-aj * n, F) - M)
            k += 1
    return out


def cluster(seed=3):
    """Four grains on a perturbed tetrahedron (edge 2R), every pair in reach, to be bonded."""
    rng = np.random.default_rng(seed)
    x = 2 * R / math.sqrt(8) * np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
    x += rng.uniform(-0.05, 0.05, x.shape) * R
    n = len(x)
    r = R * rng.uniform(0.95, 1.05, n)
    p = Particles(x, r, density=ROCK.density)
    p.v[:] = rng.normal(size=(n, 3)) * 10.0   # m/s: past yield within a step or two
    p.w[:] = rng.normal(size=(n, 3)) * 1e5
    return p


@pytest.mark.parametrize("handover", ["break", "damage"])
def test_kernel_equals_the_python_reference(handover):
    """Three steps of the kernel on a bonded cluster (random velocities and spins, the
    bonds pushed into yield and damage) against the reference, pair by pair."""
    p = cluster()
    sim = Simulation(p, BondDamageLaw(ROCK, lock_spins=False, handover=handover), dt=1e-8, reorder_every=0, allow_unstable_dt=True,
                     blowup_factor=1e30)
    n = p.n
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n)]
    assert sim.nbr.size == len(pairs)   # every pair is listed
    sim.install_bonds(np.array([p.ids[[a, b]] for a, b in pairs]))
    # every bond but nearly broken, so that the steps take some of them through the break
    sim.hist[:, H_S + B.S_KN] = -math.log(1.0 - 0.989)
    sim.hist[:, H_S + B.S_D] = 0.989
    hist = sim.hist.copy()
    order = {(i, int(sim.nbr[k])): k for i in range(n) for k in range(sim.row_start[i], sim.row_start[i + 1])}
    ref_hist = np.zeros_like(hist)
    for q, (a, b) in enumerate(pairs):
        ref_hist[q] = hist[order[(a, b)]]
    rng = np.random.default_rng(11)
    for step in range(3):
        dt = 2e-8
        sim._pair_kernel(dt)
        ref = reference_pair_forces(sim.law, p.x, p.v, p.w, p.r, sim.inv_m, ref_hist, dt, handover)
        for q, (a, b) in enumerate(pairs):
            k = order[(a, b)]
            F, Ti, Tj = ref[(a, b)]
            scale = max(np.abs(F).max(), 1e-12)
            assert np.allclose(sim.cf[k, 0:3], F, rtol=1e-9, atol=1e-9 * scale)
            assert np.allclose(sim.cf[k, 3:6], Ti, rtol=1e-9, atol=1e-9 * scale * R)
            assert np.allclose(sim.cf[k, 6:9], Tj, rtol=1e-9, atol=1e-9 * scale * R)
            assert np.allclose(sim.hist[k], ref_hist[q], rtol=1e-9, atol=1e-12 * scale)
        # move the grains by hand so that the normals turn
        p.x += p.v * dt
        p.v += rng.normal(size=p.v.shape) * 5.0
    assert (sim.hist[:, H_BOND] == 1.0).any()    # intact bonds (damaged further)
    assert (sim.hist[:, H_BOND] == -1.0).any()   # and handovers to the unbonded contact


def two_grains(gap=0.0, flags_j=DRIVEN):
    """A heavy free grain i at the origin and a driven grain j at distance 2R + gap on x."""
    x = np.array([[0.0, 0, 0], [2 * R + gap, 0, 0]])
    p = Particles(x, R, density=ROCK.density, flags=np.array([0, flags_j], np.uint8))
    p.m[0] *= 1e12          # i does not move (it must stay free: two immovable grains have no force)
    p.inertia[0] *= 1e12
    return p


def drive(p, sim, v=(0, 0, 0), w=(0, 0, 0), steps=1):
    j = p.index_of([1])[0]
    for _ in range(steps):
        p.v[j] = v
        p.w[j] = w
        sim.step()
    return j


@pytest.mark.parametrize("mode", ["stretch", "shear", "bending", "twist"])
def test_elastic_stiffness_of_each_mode(mode):
    """Small motions of j: N = k̄n A u_n, V = k̄s A u_s, M = k̄n I theta_b, T = k̄s 2I theta_t
    (PHYSICS.md), read from the pair record."""
    p = two_grains()
    sim = Simulation(p, BondDamageLaw(ROCK), dt=1e-9)
    sim.install_bonds([[0, 1]])
    bp = B.bond_params(R, R, ROCK.E_bond, ROCK.kappa_bond, ROCK.sigma_t, ROCK.sigma_c, ROCK.cohesion,
                       ROCK.u_c, ROCK.theta_c)
    steps, dt = 10, sim.dt
    speed, spin = 1e-3, 1e-1
    v, w = {"stretch": ((speed, 0, 0), (0, 0, 0)), "shear": ((0, speed, 0), (0, 0, 0)),
            "bending": ((0, 0, 0), (0, spin, 0)), "twist": ((0, 0, 0), (spin, 0, 0))}[mode]
    drive(p, sim, v, w, steps)   # each step's forces take that step's increment
    u, th = speed * dt * steps, spin * dt * steps
    F, Ti, Tj = sim.cf[0, 0:3], sim.cf[0, 3:6], sim.cf[0, 6:9]
    if mode == "stretch":
        assert F[0] == pytest.approx(-bp[B.P_KN] * u, rel=1e-6)
    elif mode == "shear":
        assert F[1] == pytest.approx(-bp[B.P_KS] * u, rel=1e-6)
    elif mode == "bending":
        # the rotation of j about y also slides its contact point: take the pure moment
        M = -(Tj - np.cross(-(R * np.array([1.0, 0, 0])), F))
        assert M[1] == pytest.approx(bp[B.P_KB] * th, rel=1e-6)
    else:
        assert -Tj[0] == pytest.approx(bp[B.P_KS] * 0.5 * bp[B.P_RB] ** 2 * th, rel=1e-6)
        assert Ti[0] == pytest.approx(-Tj[0], rel=1e-12)


def test_tension_break_records_the_event_locks_spins_and_hands_over_smoothly():
    p = two_grains()
    sim = Simulation(p, BondDamageLaw(ROCK), dt=2e-8)
    sim.install_bonds([[0, 1]])
    assert not (p.flags & SPIN_LOCKED).any()
    peak, prev, jump = 0.0, 0.0, 0.0
    for k in range(20000):
        drive(p, sim, (0.1, 0, 0))
        fx = -sim.cf[0, 0]
        peak = max(peak, fx)
        if sim.intact_bonds() == 0:
            jump = abs(fx - prev)
            break
        prev = fx
    assert sim.intact_bonds() == 0
    A = math.pi * R**2
    assert peak == pytest.approx(ROCK.sigma_t * A, rel=1e-3)
    ev = sim.broken_bonds()
    assert list(ev["mode"]) == ["tension"] and ev["time"][0] == pytest.approx(sim.time, abs=2 * sim.dt)
    assert ev["x"][0, 0] == pytest.approx(0.5 * p.x[p.index_of([1])[0], 0], rel=1e-3)
    assert jump < 2e-3 * peak            # a few steps resolve the fade: no 1 % drop
    assert (p.flags & SPIN_LOCKED).all()  # neither grain has a bond left
    assert sim.energy_balance()["dissipated_bond"] > 0.5 * ROCK.sigma_t * A * ROCK.u_c


def test_unbonded_grains_are_spin_locked_at_installation():
    p = Particles(np.array([[0.0, 0, 0], [2 * R, 0, 0], [6 * R, 0, 0]]), R, density=ROCK.density)
    sim = Simulation(p, BondDamageLaw(ROCK), dt=1e-9)
    sim.install_bonds([[0, 1]])
    assert list(p.flags[p.index_of([0, 1, 2])] & SPIN_LOCKED) == [0, 0, SPIN_LOCKED]
    p2 = Particles(p.x.copy(), R, density=ROCK.density)
    sim2 = Simulation(p2, BondDamageLaw(ROCK, lock_spins=False), dt=1e-9)
    sim2.install_bonds([[0, 1]])
    assert not (p2.flags & SPIN_LOCKED).any()


def test_installing_again_replaces_the_bonds():
    p = Particles(np.array([[0.0, 0, 0], [2 * R, 0, 0], [4 * R, 0, 0]]), R, density=ROCK.density)
    sim = Simulation(p, BondDamageLaw(ROCK), dt=1e-9)
    assert sim.install_bonds([[0, 1], [1, 2], [1, 0]]) == 2   # a pair given twice is one bond
    assert sim.intact_bonds() == 2
    assert sim.install_bonds([[1, 2]]) == 1 and sim.intact_bonds() == 1
    assert int(np.sum(sim.hist[:, H_BOND] == 1.0)) == 1
    assert list(sim.law_state.count[p.index_of([0, 1, 2])]) == [0, 1, 1]


def test_bad_bond_input_is_refused():
    p = Particles(np.array([[0.0, 0, 0], [2 * R, 0, 0], [8 * R, 0, 0]]), R, density=ROCK.density)
    sim = Simulation(p, BondDamageLaw(ROCK), dt=1e-9)
    with pytest.raises(InputError, match="beyond the law's reach"):
        sim.install_bonds([[0, 2]])
    with pytest.raises(InputError, match="two different particle ids"):
        sim.install_bonds([[1, 1]])
    from femdem.dem import LinearLaw
    with pytest.raises(InputError, match="'handover' must be"):
        BondDamageLaw(ROCK, handover="later")
    with pytest.raises(InputError, match="has no bonds"):
        Simulation(p, LinearLaw(kn=1e5), dt=1e-9).install_bonds([[0, 1]])


def bonded_block(n_side=4, seed=0):
    """A small lattice block of bonded grains with a little size scatter, between a fixed
    floor and a plate that moves down."""
    rng = np.random.default_rng(seed)
    g = np.arange(n_side) * 2 * R
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) + R
    x += rng.uniform(-0.02, 0.02, x.shape) * R
    r = R * rng.uniform(0.97, 1.0, len(x))
    p = Particles(x, r, density=ROCK.density)
    return p


def test_history_survives_rebuilds_and_reordering():
    """The same loaded bonded block stepped with the particles reordered at every rebuild
    and never reordered ends in the same state: bond states follow their pairs, with the
    sign flips of a swapped pair."""
    finals = []
    for reorder in (0, 1):
        p = bonded_block()
        top = p.x[:, 2].max() + R
        walls = [Plane([0, 0, 0], [0, 0, 1]), Plane([0, 0, top], [0, 0, -1], velocity=(0, 0, -0.5))]
        sim = Simulation(p, BondDamageLaw(ROCK), walls, dt=2e-9, reorder_every=reorder, skin=1e-6)
        pairs = np.argwhere(np.triu(np.linalg.norm(p.x[:, None] - p.x[None], axis=2) < 2.1 * R, 1))
        sim.install_bonds(pairs)
        sim.run(3000)
        assert sim.rebuilds > 3
        o = np.argsort(p.ids)
        finals.append((p.x[o].copy(), p.w[o].copy(), sim.intact_bonds(), sim.energy_balance()))
    (x0, w0, b0, e0), (x1, w1, b1, e1) = finals
    assert b0 == b1
    assert np.allclose(x0, x1, rtol=0, atol=1e-9 * R)
    assert e0["dissipated_bond"] == pytest.approx(e1["dissipated_bond"], rel=1e-6, abs=1e-30)


def crush(safety, handover, depth, speed=2.0):
    p = bonded_block(seed=1)
    top = p.x[:, 2].max() + R
    walls = [Plane([0, 0, 0], [0, 0, 1]), Plane([0, 0, top], [0, 0, -1], velocity=(0, 0, -speed))]
    sim = Simulation(p, BondDamageLaw(ROCK, restitution=0.5, handover=handover), walls, safety=safety, skin=4e-6)
    n_bonds = sim.install_bonds(np.argwhere(np.triu(np.linalg.norm(p.x[:, None] - p.x[None], axis=2) < 2.1 * R, 1)))
    sim.run(int(depth * R / (speed * sim.dt)))
    return sim, n_bonds


@pytest.mark.parametrize("handover,depth", [("break", 0.8), ("damage", 1.6)])
def test_crushed_bonded_block_keeps_its_energy_ledger(handover, depth):
    """A plate crushes a bonded block past bond failure (local damping off): bond damage
    dissipates and the ledger closes. With handover="break" the broken pairs' far-field
    forces appear within a step, so the ledger closes to first order in dt: below 3e-3 of
    the energy scale at 0.5 of the stable step, 4 times smaller steps at least 2.5 times
    closer. With "damage" the unbonded contacts start from zero force: no energy is put
    in and the ledger closes to 1e-4."""
    errs = []
    for safety in (0.5, 0.125) if handover == "break" else (0.5,):
        sim, n_bonds = crush(safety, handover, depth)
        bal = sim.energy_balance()
        broken = n_bonds - sim.intact_bonds()
        assert broken > 0.1 * n_bonds
        assert len(sim.broken_bonds()["time"]) == broken
        assert bal["dissipated_bond"] > 0.02 * bal["work"]
        if handover == "break":
            assert bal["work_bond_handover"] > 0.0
        else:
            assert abs(bal["work_bond_handover"]) < 1e-3 * bal["work"]
        errs.append(abs(bal["created"]) / bal["scale"])
    if handover == "break":
        assert errs[0] < 3e-3
        assert errs[1] < errs[0] / 2.5
    else:
        assert errs[0] < 1e-4
