"""Chung & Ooi (2011) particle-impact tests 1-8 (docs/theory.md, section 1), as functions that
run the scene with the Hertz-Mindlin law and return what was measured next to the
closed-form answer. ``tests/dem/test_chung_ooi.py`` asserts on them; ``cases/chung_ooi.py``
tabulates the errors. Each takes ``comm``: None (or one rank) runs the scene as a Simulation,
more ranks spread it over them (DistributedSimulation; every call is then collective).
"""

import math

import numpy as np
from mpi4py import MPI

from ..dem import FIXED, HertzMindlinLaw, Particles, Plane, Simulation
from ..dem.distributed import DistributedSimulation
from ..timing import Timer

# the phase timer that every simulation of these tests books into (cases/chung_ooi.py prints it)
TIMER = Timer()

# Hertz contact time: t_c = 2 (delta_max / v) * int_0^1 (1 - x^(5/2))^(-1/2) dx
HERTZ_TIME_INTEGRAL = 0.4 * math.gamma(0.4) * math.gamma(0.5) / math.gamma(0.9)
STEPS_PER_CONTACT = 2000

MATERIALS = {  # E (Pa), nu, density (kg/m^3)
    "glass": (48e9, 0.20, 2800),
    "limestone": (20e9, 0.25, 2500),
    "al_alloy": (70e9, 0.30, 2699),
    "mg_alloy": (40e9, 0.35, 1800),
    "al_oxide": (380e9, 0.23, 4000),
    "cast_iron": (100e9, 0.25, 7000),
    "steel": (208e9, 0.30, 7850),
    "polyethylene": (1e9, 0.40, 1400),
    "al_alloy_6": (70e9, 0.33, 2700),
    "nylon": (2.5e9, 0.40, 1000),
}


def hertz(E1, nu1, E2, nu2, R1, R2, m1, m2, v):
    """Analytical Hertz impact at relative speed v: (peak force N, max overlap m, contact time s).
    E2, R2 or m2 = inf stand for a rigid plane / fixed body."""
    inv = (1 - nu1**2) / E1 + (0.0 if math.isinf(E2) else (1 - nu2**2) / E2)
    Es = 1.0 / inv
    Rs = R1 if math.isinf(R2) else R1 * R2 / (R1 + R2)
    ms = m1 if math.isinf(m2) else m1 * m2 / (m1 + m2)
    dmax = (15 * ms * v**2 / (16 * Es * math.sqrt(Rs))) ** 0.4
    fmax = 4.0 / 3.0 * Es * math.sqrt(Rs) * dmax**1.5
    return fmax, dmax, 2 * dmax / v * HERTZ_TIME_INTEGRAL


def sphere_mass(R, rho):
    return rho * 4.0 / 3.0 * math.pi * R**3


def simulation(particles, law, walls=(), comm=None, **options):
    """The scene as a Simulation booking into TIMER, or with ``comm`` of more than one rank
    spread over its ranks (``particles`` from rank 0)."""
    if comm is not None and comm.size > 1:
        return DistributedSimulation(
            comm, particles if comm.rank == 0 else None, law, walls, timer=TIMER, **options
        )
    return Simulation(particles, law, walls, timer=TIMER, **options)


def grain_state(sim, name, ids):
    """The Particles field ``name`` of the grains ``ids`` (rows in that order), on every rank
    (collective when the scene is spread)."""
    if isinstance(sim, DistributedSimulation):
        return sim.gathered(name)[np.asarray(ids)]  # (ordered by id; the ids here are 0..n-1)
    return getattr(sim.p, name)[sim.p.index_of(ids)].copy()


def run_impact(sim, max_steps=200_000):
    """Step until the first contact has started and ended; return (peak |F| on particle 0 in N,
    contact time in s). Collective when the scene is spread."""
    spread = isinstance(sim, DistributedSimulation)
    peak, started, steps_in = 0.0, False, 0
    for _ in range(max_steps):
        sim.step()
        n = sim.n_own if spread else sim.p.n
        k0 = np.flatnonzero(sim.p.ids[:n] == 0)  # (on its owner only when spread)
        f0 = float(np.linalg.norm(sim.p.f[k0[0]])) if k0.size else 0.0
        contacts = int(sim.p.ncontact[:n].sum())
        # one message: is there a contact on any rank, and grain 0's force (on its owner)
        if spread:
            both = np.array([contacts, f0], dtype=float)
            sim.comm.Allreduce(MPI.IN_PLACE, both, op=MPI.MAX)
            contacts, f0 = int(both[0]), float(both[1])
        if contacts > 0:
            started = True
            steps_in += 1
            peak = max(peak, f0)
        elif started:
            break
    if not (started and steps_in > 100):
        raise RuntimeError("the impact was not resolved")
    sim.run(20)
    return peak, steps_in * sim.dt


def contact_point_tangential(v, w, R):
    """x-velocity of the bottom point of a sphere (the contact with a floor below it), m/s."""
    return float(v[0] + np.cross(w, [0.0, 0.0, -R])[0])


def sphere_on_plane(material, R, vel, spin=(0, 0, 0), mu=0.0, e=1.0, comm=None):
    """A sphere just above a rigid floor z = 0, moving at ``vel``."""
    E, nu, rho = MATERIALS[material]
    m = sphere_mass(R, rho)
    _, _, tc = hertz(E, nu, math.inf, 0.25, R, math.inf, m, math.inf, abs(vel[2]))
    p = Particles([[0.0, 0.0, R * (1 + 1e-4)]], [R], density=rho, velocities=[vel], spins=[spin])
    law = HertzMindlinLaw(E=E, nu=nu, mu=mu, restitution=e)
    return simulation(
        p,
        law,
        [Plane([0, 0, 0], [0, 0, 1], material={"E": math.inf})],
        comm=comm,
        dt=tc / STEPS_PER_CONTACT,
        skin=0.5 * R,
    )


def test1(material, comm=None):
    """Two equal spheres R = 0.01 m at +-10 m/s."""
    E, nu, rho = MATERIALS[material]
    R, v = 0.01, 10.0
    m = sphere_mass(R, rho)
    fmax, _, tc = hertz(E, nu, E, nu, R, R, m, m, 2 * v)
    p = Particles(
        [[-R - 1e-5, 0, 0], [R + 1e-5, 0, 0]],
        [R, R],
        density=rho,
        velocities=[[v, 0, 0], [-v, 0, 0]],
    )
    sim = simulation(
        p, HertzMindlinLaw(E=E, nu=nu), comm=comm, dt=tc / STEPS_PER_CONTACT, skin=0.2 * R
    )
    peak, t_contact = run_impact(sim)
    e = -grain_state(sim, "v", [0])[0, 0] / v
    return {"peak_force": (peak, fmax), "contact_time": (t_contact, tc), "restitution": (e, 1.0)}


def test2(material, comm=None):
    """Sphere R = 0.1 m on a rigid plane at 0.2 m/s."""
    E, nu, rho = MATERIALS[material]
    R, v = 0.1, 0.2
    fmax, _, tc = hertz(E, nu, math.inf, 0.25, R, math.inf, sphere_mass(R, rho), math.inf, v)
    sim = sphere_on_plane(material, R, [0, 0, -v], comm=comm)
    peak, t_contact = run_impact(sim)
    vz = grain_state(sim, "v", [0])[0, 2]
    return {
        "peak_force": (peak, fmax),
        "contact_time": (t_contact, tc),
        "restitution": (vz / v, 1.0),
    }


def test3(material, e, comm=None):
    """Sphere R = 2.5 mm on a plane at 3.9 m/s with restitution e."""
    v = 3.9
    sim = sphere_on_plane(material, 2.5e-3, [0, 0, -v], e=e, comm=comm)
    run_impact(sim)
    return {"restitution": (grain_state(sim, "v", [0])[0, 2] / v, e)}


def test4(angle_deg, comm=None):
    """Oblique impact on a plane, 3.9 m/s at ``angle_deg`` from the normal, aluminium oxide."""
    V, mu, e = 3.9, 0.092, 0.98
    th = math.radians(angle_deg)
    vt, vn = V * math.sin(th), V * math.cos(th)
    sim = sphere_on_plane("al_oxide", 2.5e-3, [vt, 0, -vn], mu=mu, e=e, comm=comm)
    run_impact(sim)
    return {
        "tangential_restitution": (
            grain_state(sim, "v", [0])[0, 0] / vt,
            1 - mu * (1 + e) / math.tan(th),
        ),
        "sliding": math.tan(th) > 3.5 * mu * (1 + e),
    }


def test5(material, psi1, comm=None):
    """Oblique impact of a 10 um sphere, normal 5 m/s, at normalised incidence psi1."""
    R, vn, mu, e = 1e-5, 5.0, 0.3, 1.0
    vt = psi1 * mu * (1 + e) * vn / 2
    sim = sphere_on_plane(material, R, [vt, 0, -vn], mu=mu, e=e, comm=comm)
    run_impact(sim)
    v, w = grain_state(sim, "v", [0])[0], grain_state(sim, "w", [0])[0]
    psi2 = 2 * contact_point_tangential(v, w, R) / (mu * (1 + e) * vn)
    return {"psi2": (psi2, psi1 - 7.0), "sliding": psi1 > 7.0}


def test6(material, Vt, comm=None):
    """Normal impact at 0.2 m/s of a spinning sphere whose contact point moves at Vt."""
    R, vn, mu, e = 0.1, 0.2, 0.4, 0.5
    sim = sphere_on_plane(material, R, [0, 0, -vn], spin=[0.0, -Vt / R, 0.0], mu=mu, e=e, comm=comm)
    run_impact(sim)
    beta = (
        -contact_point_tangential(grain_state(sim, "v", [0])[0], grain_state(sim, "w", [0])[0], R)
        / Vt
    )
    x = 3.5 * mu * (1 + e) * vn / Vt
    return {"beta": (beta, -1 + x), "sliding": x < 1.0}


def test7(spin=5.0, comm=None):
    """Two equal spheres with equal and opposite spins, head on at 0.2 m/s each.
    Returns the final state of both, in their original order."""
    R, v = 0.01, 0.2
    E, nu, rho = MATERIALS["al_alloy"]
    m = sphere_mass(R, rho)
    _, _, tc = hertz(E, nu, E, nu, R, R, m, m, 2 * v)
    p = Particles(
        [[-R - 1e-6, 0, 0], [R + 1e-6, 0, 0]],
        [R, R],
        density=rho,
        velocities=[[v, 0, 0], [-v, 0, 0]],
        spins=[[0, 0, spin], [0, 0, -spin]],
    )
    sim = simulation(
        p,
        HertzMindlinLaw(E=E, nu=nu, mu=0.4, restitution=0.5),
        comm=comm,
        dt=tc / STEPS_PER_CONTACT,
        skin=0.2 * R,
    )
    run_impact(sim)
    return tuple(grain_state(sim, name, [0, 1]) for name in ("x", "v", "w"))


def test8(Vt, comm=None):
    """A spinning sphere R = 0.1 m hitting a fixed sphere R = 0.5 m, as test 6."""
    R1, R2, vn, mu, e = 0.1, 0.5, 0.2, 0.4, 0.5
    E, nu, rho = MATERIALS["al_alloy_6"]
    _, _, tc = hertz(E, nu, E, nu, R1, R2, sphere_mass(R1, rho), math.inf, vn)
    p = Particles(
        [[0, 0, R2 + R1 + 1e-5], [0, 0, 0]],
        [R1, R2],
        density=rho,
        velocities=[[0, 0, -vn], [0, 0, 0]],
        spins=[[0, -Vt / R1, 0], [0, 0, 0]],
        flags=[0, FIXED],
    )
    sim = simulation(
        p,
        HertzMindlinLaw(E=E, nu=nu, mu=mu, restitution=e),
        comm=comm,
        dt=tc / STEPS_PER_CONTACT,
        skin=0.1 * R1,
    )
    run_impact(sim)
    v, w = grain_state(sim, "v", [0])[0], grain_state(sim, "w", [0])[0]
    beta = -contact_point_tangential(v, w, R1) / Vt
    x = 3.5 * mu * (1 + e) * vn / Vt
    return {"beta": (beta, -1 + x), "restitution": (v[2] / vn, e), "sliding": x < 1.0}


def rel_err(pair):
    got, want = pair
    return abs(got - want) / abs(want) if want != 0 else abs(got)
