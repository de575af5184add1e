"""The soft-rock law in the pair kernel (femdem/dem/softrock/law.py; its pure-Python reference
is in test_kernels_reference.py): the elastic stiffness of each bond mode
through the kinematics (stretch, shear, bending, twist), a tension break with its event,
spin locking, history carried through list rebuilds and reordering, and the energy ledger
of a bonded sample crushed past failure."""

import math

import numpy as np
import pytest

from femdem.dem import DRIVEN, SPIN_LOCKED, BondDamageLaw, Particles, Plane, Simulation
from femdem.dem.softrock import SoftRock
from femdem.dem.softrock import bond as B
from femdem.dem.softrock.law import H_BOND
from femdem.errors import InputError

R = 50e-6
ROCK = SoftRock()


def two_grains(gap=0.0, flags_j=DRIVEN):
    """A heavy free grain i at the origin and a driven grain j at distance 2R + gap on x."""
    x = np.array([[0.0, 0, 0], [2 * R + gap, 0, 0]])
    p = Particles(x, R, density=ROCK.density, flags=np.array([0, flags_j], np.uint8))
    p.m[0] *= 1e12  # i does not move (it must stay free: two immovable grains have no force)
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
    (docs/theory.md), read from the pair record."""
    p = two_grains()
    sim = Simulation(p, BondDamageLaw(ROCK), dt=1e-9)
    sim.install_bonds([[0, 1]])
    bp = B.bond_params(
        R,
        R,
        ROCK.E_bond,
        ROCK.kappa_bond,
        ROCK.sigma_t,
        ROCK.sigma_c,
        ROCK.cohesion,
        ROCK.u_c,
        ROCK.theta_c,
    )
    steps, dt = 10, sim.dt
    speed, spin = 1e-3, 1e-1
    v, w = {
        "stretch": ((speed, 0, 0), (0, 0, 0)),
        "shear": ((0, speed, 0), (0, 0, 0)),
        "bending": ((0, 0, 0), (0, spin, 0)),
        "twist": ((0, 0, 0), (spin, 0, 0)),
    }[mode]
    drive(p, sim, v, w, steps)  # each step's forces take that step's increment
    u, th = speed * dt * steps, spin * dt * steps
    owner = int(np.flatnonzero(np.diff(sim.row_start))[0])  # i of the only listed pair
    F, Ti, Tj = sim.cf[0, 0:3], p.t[owner], sim.cf[0, 3:6]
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
    for _k in range(20000):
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
    assert list(ev["mode"]) == ["tension"] and ev["time"][0] == pytest.approx(
        sim.time, abs=2 * sim.dt
    )
    assert ev["x"][0, 0] == pytest.approx(0.5 * p.x[p.index_of([1])[0], 0], rel=1e-3)
    assert jump < 2e-3 * peak  # a few steps resolve the fade: no 1 % drop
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
    assert sim.install_bonds([[0, 1], [1, 2], [1, 0]]) == 2  # a pair given twice is one bond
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
    with pytest.raises(InputError, match="'update' must be 'closest-point' .* or 'authors'"):
        BondDamageLaw(ROCK, update="newton")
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
    sim = Simulation(
        p, BondDamageLaw(ROCK, restitution=0.5, handover=handover), walls, safety=safety, skin=4e-6
    )
    n_bonds = sim.install_bonds(
        np.argwhere(np.triu(np.linalg.norm(p.x[:, None] - p.x[None], axis=2) < 2.1 * R, 1))
    )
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


def test_breaks_in_a_step_that_also_renews_lists_are_booked():
    """A skin so thin that every step renews the wall lists or the whole list: a bond that
    breaks in such a step is still booked (event, count, spin lock), so the bonds counted per
    grain stay the intact bonds of the pair history."""
    p = bonded_block(seed=1)
    top = p.x[:, 2].max() + R
    walls = [Plane([0, 0, 0], [0, 0, 1]), Plane([0, 0, top], [0, 0, -1], velocity=(0, 0, -2.0))]
    sim = Simulation(p, BondDamageLaw(ROCK, restitution=0.5), walls, safety=0.5, skin=1e-9)
    rows = np.argwhere(np.triu(np.linalg.norm(p.x[:, None] - p.x[None], axis=2) < 2.1 * R, 1))
    n_bonds = sim.install_bonds(p.ids[rows])  # (bonds are given by grain ids)
    assert 2.0 * sim.dt > 0.5e-9  # the plate alone travels half the skin in every step
    sim.run(int(1.6 * R / (2.0 * sim.dt)))
    intact = int(np.sum(sim.hist[:, H_BOND] == 1.0))
    assert n_bonds - intact > 0.1 * n_bonds
    assert sim.intact_bonds() == intact
    assert len(sim.broken_bonds()["time"]) == n_bonds - intact
