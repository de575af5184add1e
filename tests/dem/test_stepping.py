"""The compiled stepping (many steps per call) against the step-by-step path driven from
Python: the same kernels called one step at a time, walls moved and servos updated by the
Python wall and servo objects, and the energy ledger kept by a plain-Python reference of
its bookkeeping. Positions, velocities, contact and bond histories and the ledger agree to
roundoff, for the linear law with walls and servos and for the bonded law with breaks; the
threaded and the serial kernels give the same numbers."""

import numpy as np
import pytest
from scenes import bonded_scene

from femdem.dem import Cylinder, LinearLaw, Particles, Plane, Servo, Simulation
from femdem.dem import kernels as K
from femdem.dem.servo import Area, Length
from femdem.dem.walls import N_REACT

INC = (
    "work_gravity",
    "work_walls",
    "work_driven",
    "work_external",
    "work_constraint",
    "work_bond_handover",
    "dissipated_damping",
    "dissipated_contact_normal",
    "dissipated_contact_tangential",
    "dissipated_bond",
)


class PythonLedger:
    """The energy ledger's bookkeeping in plain Python: increments summed per step, works by
    the trapezoid rule (half the first and the last step's increments taken off)."""

    def __init__(self):
        self.acc = None

    def book(self, e, pair, lock, wall_fix):
        inc = {
            "work_gravity": e[K.W_GRAV],
            "work_walls": e[K.W_WALL] + wall_fix,
            "work_driven": e[K.W_DRIVEN],
            "work_external": e[K.W_EXT],
            "work_constraint": 0.0,
            "work_bond_handover": pair[K.O_HANDOVER],
            "dissipated_damping": e[K.D_DAMP],
            "dissipated_contact_normal": pair[K.O_DN] + e[K.D_WALL_N],
            "dissipated_contact_tangential": pair[K.O_DT] + e[K.D_WALL_T],
            "dissipated_bond": pair[K.O_BOND_DISS] + lock,
        }
        self.now = {
            "kinetic_translation": e[K.E_KIN_T],
            "kinetic_rotation": e[K.E_KIN_R],
            "strain": pair[K.O_STRAIN] + e[K.E_WALL],
        }
        if self.acc is None:
            self.E0 = sum(self.now.values())
            self.first = dict(inc)
            self.acc = {k: 0.0 for k in INC}
        for k in INC:
            self.acc[k] += inc[k]
        self.last = inc

    def balance(self):
        trap = {k: self.acc[k] - 0.5 * (self.first[k] + self.last[k]) for k in INC}
        work = sum(trap[k] for k in INC[:5]) + self.acc["work_bond_handover"]
        dissipated = sum(trap[k] for k in INC[6:])
        return {
            **self.now,
            "work": work,
            "dissipated": dissipated,
            "created": sum(self.now.values()) - self.E0 - work + dissipated,
        }


def python_steps(sim, nsteps):
    """Step ``sim`` ``nsteps`` times from Python, one kernel call at a time, every wall
    checked against every particle."""
    p, led = sim.p, PythonLedger()
    nw = len(sim.walls)
    # every wall looks at every particle (no wall lists)
    every_start = np.arange(nw + 1, dtype=np.int64) * p.n
    every_row = np.tile(np.arange(p.n, dtype=np.int64), nw)
    for _ in range(nsteps):
        g, wv = sim.wall_geometry()
        sim.pair_forces(sim.dt, into=(p.f, p.t, p.ncontact))
        K.wall_forces(sim.law.pair_force)(
            sim.wparams,
            sim.wkind,
            g,
            wv,
            sim.whist,
            every_start,
            every_row,
            p.x,
            p.v,
            p.w,
            p.r,
            sim.inv_m,
            sim._fw,
            sim._tw,
            sim._ncw,
            sim.dt,
            sim._chunks[1],
            sim._int_out,
        )
        K.integrate()(
            p.x,
            p.v,
            p.w,
            p.f,
            p.t,
            p.r,
            p.m,
            sim.inv_m,
            sim.inv_i,
            p.flags,
            p.ncontact,
            p.f_ext,
            bool(p.f_ext.any()),
            sim._fw,
            sim._tw,
            sim._ncw,
            sim.rev_start,
            sim.rev_k,
            sim.touch,
            sim.cf,
            *sim.gravity,
            sim.dt,
            sim.alpha,
            sim.visc,
            nw * N_REACT,
            sim._chunks[1],
            sim._int_out,
        )
        sums = sim._int_out.sum(axis=0)
        wall_fix = 0.0
        for wi, wl in enumerate(sim.walls):
            react = sums[wi * N_REACT : (wi + 1) * N_REACT]
            wl.set_reaction(react)
            # the wall's work over its move is its velocity times the mean force at the move's
            # two ends; the kernel booked this step's force at the current velocity, so the
            # change of velocity since the last move takes half this step's force
            now = np.r_[wl.velocity, wl.radial_speed()]
            prev = now if wl.moved is None else wl.moved
            dw = react[0:3] @ (prev[:3] - now[:3])
            if isinstance(wl, Cylinder):
                dw += (1.0 if wl.inside else -1.0) * react[6] * (prev[3] - now[3])
            wall_fix -= 0.5 * sim.dt * dw
            wl.moved = now
            wl.advance(sim.dt)
        for s in sim.servos:
            s.update(sim.dt)
        pair = sim._pair_out.sum(axis=0)
        lock = 0.0
        if pair[K.O_EVENTS] > 0:
            # sim's own ledger never starts here, so locks land in _lock_extra
            before = sim._lock_extra
            sim.law_state.after_events(sim.time)
            lock, sim._lock_extra = sim._lock_extra - before, 0.0
        led.book(sums[nw * N_REACT :], pair, lock, wall_fix)
        sim.time += sim.dt
        sim.steps += 1
        if (((p.x - sim.x_ref) ** 2).sum(axis=1)).max() > (0.5 * sim.skin) ** 2:
            sim.rebuild_list(
                reorder=sim.reorder_every > 0 and sim.rebuilds % sim.reorder_every == 0
            )
    return led


def linear_scene(parallel=None, local_damping=0.1, viscous_damping=5.0):
    """Grains in a cylinder under a servo-held cylinder wall and a servo-held platen, with
    gravity, local and viscous damping."""
    rng = np.random.default_rng(3)
    g = (np.arange(6) - 2.5) * 1.0e-3
    x = np.stack(np.meshgrid(g, g, g + 3.05e-3, indexing="ij"), -1).reshape(-1, 3)
    x = x[np.hypot(x[:, 0], x[:, 1]) < 2.6e-3]
    x += rng.normal(0, 2e-5, x.shape)
    r = rng.uniform(0.45e-3, 0.5e-3, len(x))
    p = Particles(x, r, density=2500.0, velocities=rng.normal(0, 0.02, x.shape))
    cyl = Cylinder([0, 0, 0], [0, 0, 1], 3.2e-3, -1e-3, 1e-2, name="cell")
    floor = Plane([0, 0, 0], [0, 0, 1], name="floor")
    top = Plane([0, 0, 6.3e-3], [0, 0, -1], name="platen")
    law = LinearLaw(kn=2e3, ks=1e3, mu=0.4, gamma_n=20.0, gamma_t=10.0)
    sim = Simulation(
        p,
        law,
        [cyl, floor, top],
        gravity=(0, 0, -9.81),
        local_damping=local_damping,
        viscous_damping=viscous_damping,
        skin=5e-5,
        safety=0.4,
        parallel=parallel,
    )
    sim.servos = [
        Servo(cyl, 50.0, relax=0.1, vmax=0.05),
        Servo(
            top,
            50.0,
            area=Area(np.pi, Length.radius(cyl), Length.radius(cyl)),
            relax=0.1,
            vmax=0.05,
        ),
    ]
    return sim


def state(sim):
    p = sim.p
    o = np.argsort(p.ids)
    return p.x[o], p.v[o], p.w[o]


def compare(a, b, rtol):
    for u, v in zip(state(a), state(b)):
        scale = np.abs(v).max()
        np.testing.assert_allclose(u, v, rtol=0, atol=rtol * scale)
    assert np.array_equal(a.nbr, b.nbr) and a.rebuilds == b.rebuilds
    np.testing.assert_allclose(
        a.hist, b.hist, rtol=0, atol=rtol * max(np.abs(b.hist).max(), 1e-300)
    )


@pytest.mark.parametrize(
    "scene,steps", [(linear_scene, 3000), (bonded_scene, 1500)], ids=["linear", "bonded"]
)
def test_compiled_stepping_matches_step_by_step(scene, steps):
    ref, new = scene(), scene()
    led = python_steps(ref, steps)
    new.run(steps)
    assert new.steps == ref.steps == steps
    assert ref.rebuilds > 2, "the scene must rebuild its list a few times"
    compare(new, ref, 1e-9)
    for wa, wb in zip(new.walls, ref.walls):
        np.testing.assert_allclose(wa.geometry(), wb.geometry(), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(
            wa.force, wb.force, rtol=1e-8, atol=1e-12 * max(np.abs(wb.force).max(), 1e-300)
        )
    bal, want = new.energy_balance(), led.balance()
    scale = max(abs(want["work"]), abs(want["dissipated"]), 1e-300)
    for k in ("kinetic_translation", "kinetic_rotation", "strain", "work", "dissipated", "created"):
        assert bal[k] == pytest.approx(want[k], rel=0, abs=1e-8 * scale), k
    if new.law.pair_events:
        assert new.intact_bonds() == ref.intact_bonds() < new.bonds_installed
        a, b = new.broken_bonds(), ref.broken_bonds()
        assert len(a["time"]) == len(b["time"]) > 0
        np.testing.assert_allclose(a["time"], b["time"], rtol=1e-12)


@pytest.mark.parametrize("scene", [linear_scene, bonded_scene], ids=["linear", "bonded"])
def test_threaded_and_serial_kernels_agree(scene):
    a, b = scene(parallel=True), scene(parallel=False)
    a.run(1000)
    b.run(1000)
    compare(a, b, 1e-12)
    assert a.energy_balance()["created"] == pytest.approx(
        b.energy_balance()["created"], abs=1e-12 * a.energy_balance()["scale"]
    )


@pytest.mark.parametrize("scene", [linear_scene, bonded_scene], ids=["linear", "bonded"])
def test_a_scene_made_serial_goes_on_threaded(scene):
    """A scene pickled by a process on one thread and stepped on this one's threads
    (``use_threads``) goes on as if it had been threaded throughout, to roundoff."""
    import pickle

    import numba

    serial = scene(parallel=False)
    serial.run(300)
    assert not serial.use_threads(parallel=False)  # (nothing to change)
    moved = pickle.loads(pickle.dumps(serial))
    assert moved.use_threads(parallel=True)
    assert moved.parallel and moved.nthreads == numba.get_num_threads()
    assert moved.nchunks == max(1, min(moved.p.n, 4 * moved.nthreads))
    threaded = scene(parallel=True)
    for sim in (serial, moved, threaded):
        sim.run(700 if sim is not threaded else 1000)
    compare(moved, threaded, 1e-12)
    compare(moved, serial, 1e-12)
    e = moved.energy_balance()
    assert e["created"] == pytest.approx(serial.energy_balance()["created"], abs=1e-12 * e["scale"])


@pytest.mark.parametrize("parallel", [None, True], ids=["default", "threaded"])
def test_callbacks_and_chunks_do_not_change_the_run(parallel, monkeypatch):
    """Stopping every 7 steps for a callback gives the run of one call; on threads the step's
    chunks are also re-cut between list rebuilds, at the same steps either way."""
    from femdem.dem import kernels as K
    from femdem.dem import simulation

    cuts = []
    real = K.step_chunks
    monkeypatch.setattr(simulation.K, "step_chunks", lambda *a: cuts.append(1) or real(*a))
    # (this scene rebuilds its list every ten steps or so)
    monkeypatch.setattr(simulation, "RECHUNK_STEPS", 4)
    a, b = linear_scene(parallel), linear_scene(parallel)
    seen = []
    a.run(700, callback=lambda s: seen.append(s.steps), every=7)
    b.run(700)
    assert seen == list(range(7, 701, 7))
    compare(a, b, 0.0)
    assert a.energy_balance() == b.energy_balance()
    if parallel:
        assert len(cuts) > 2 * (a.rebuilds + 1), "chunks re-cut between the rebuilds too"
        assert a._chunked_at == b._chunked_at and np.array_equal(a._chunks, b._chunks)


def test_chunks_are_shared_only_by_a_scene_that_outgrows_the_cache(monkeypatch):
    """A threaded scene whose arrays exceed SHARED_CHUNKS_CACHES caches gives its three kernels
    one set of chunks, a smaller one each kernel its own; the cache size is kept through a
    checkpoint (a resumed run cuts the same chunks), and the run's positions do not depend on
    the kind."""
    import pickle

    from femdem.dem import kernels as K
    from femdem.dem import simulation

    kinds = []
    real = K.step_chunks
    monkeypatch.setattr(simulation.K, "step_chunks", lambda *a: kinds.append(a[-1]) or real(*a))
    a, b = linear_scene(True), linear_scene(True)
    a.cache_bytes = 10 * a.state_bytes()
    b.cache_bytes = 1
    for sim, shared in ((a, False), (b, True)):
        kinds.clear()
        sim.run(300)
        assert kinds and set(kinds) == {shared}
    if a.nthreads > 1 and a.nchunks % a.nthreads == 0:
        assert np.array_equal(b._chunks[0], b._chunks[1])
        # (the chunks kept were cut at the last re-cut, for the contacts then)
        apart = a._cut_chunks()
        assert np.array_equal(apart[0], K.pair_chunks(a.row_start, a.touch, a.nchunks))
        assert not np.array_equal(apart[0], apart[1])
    # (the wall reactions a servo reads are summed in other chunks: roundoff apart)
    compare(a, b, 1e-9)
    assert pickle.loads(pickle.dumps(b)).cache_bytes == 1


@pytest.mark.parametrize("parallel", [True, False], ids=["threaded", "serial"])
def test_undamped_integration_is_the_damped_one_at_zero_damping(parallel):
    """A scene without damping steps with the integration that leaves damping out; it gives
    the damped kernel's numbers at zero damping bit for bit."""
    a, b = linear_scene(parallel, 0.0, 0.0), linear_scene(parallel, 0.0, 0.0)
    assert not a._damped()
    b._damped = lambda: True
    a.run(1500)
    b.run(1500)
    assert a.rebuilds > 2
    compare(a, b, 0.0)
    assert a.energy_balance() == b.energy_balance()
