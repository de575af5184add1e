"""The DEM spread over ranks (``DistributedSimulation``) on any number of ranks (``make test``
runs it on two, ``tests/dem/test_domain_ranks.py`` on three): the same run as on one rank to
roundoff, plain and bonded (with breaks and spin locks), and no grain lost or doubled while
grains cross the cuts."""

import numpy as np
import pytest
from mpi4py import MPI

from femdem.dem import BondDamageLaw, LinearLaw, Particles, Plane, Servo, Simulation
from femdem.dem.distributed import DistributedSimulation
from femdem.dem.softrock import SoftRock
from femdem.errors import InputError

comm = MPI.COMM_WORLD
OPTS = dict(gravity=(0, 0, -50.0), local_damping=0.0, viscous_damping=5.0, skin=5e-5, safety=0.4)


def box_scene(spacing=0.98e-3, jitter=5e-6, r_lo=0.495e-3):
    """224 grains (14 x 4 x 4) of a cubic lattice pressed 2 % into each other in a long box of
    six walls, squeezed along the slabs by an end wall moving in, under gravity with a
    servo-held lid, small random start velocities, viscous damping: some 540 contacts, 30 to
    50 across each cut, rebuilds, slip and spin. Local damping is left out: its switch on the
    velocity's sign turns roundoff into differences of alpha |F| and the runs part within a
    few hundred steps; without it the 1- and k-rank runs stay within 1e-11 over 1,000 steps."""
    rng = np.random.default_rng(3)
    gx = 0.5e-3 + np.arange(14) * spacing
    g = 0.5e-3 + np.arange(4) * spacing
    x = np.stack(np.meshgrid(gx, g, g, indexing="ij"), -1).reshape(-1, 3) + rng.normal(
        0, jitter, (224, 3)
    )
    r = rng.uniform(r_lo, 0.5e-3, len(x))
    p = Particles(x, r, density=2500.0, velocities=rng.normal(0, 0.01, x.shape))
    hx, hy = gx[-1] + 0.5e-3, g[-1] + 0.5e-3
    walls = [
        Plane([0, 0, 0], [1, 0, 0], name="x0"),
        Plane([hx, 0, 0], [-1, 0, 0], velocity=(-0.05, 0, 0), name="x1"),
        Plane([0, 0, 0], [0, 1, 0], name="y0"),
        Plane([0, hy, 0], [0, -1, 0], name="y1"),
        Plane([0, 0, 0], [0, 0, 1], name="floor"),
        Plane([0, 0, hy], [0, 0, -1], name="lid"),
    ]
    law = LinearLaw(kn=2e3, ks=1e3, mu=0.4, gamma_n=20.0, gamma_t=10.0)
    return p, law, walls, [Servo(walls[5], 2e4, area=hx * hy, relax=0.1, vmax=0.05)]


def _histories(sim):
    """Every computed pair's history over all ranks, {(id, id): (history from the smaller id,
    touch)}."""
    keys, vals = sim._pair_histories()
    keys = np.concatenate(sim.comm.allgather(keys))
    vals = np.concatenate(sim.comm.allgather(vals))
    return {tuple(k): v for k, v in zip(keys.tolist(), vals)}


def _run(c, steps):
    p, law, walls, servos = box_scene()
    sim = DistributedSimulation(c, p if c.rank == 0 else None, law, walls, servos, **OPTS)
    sim.run(steps)
    out = {k: sim.gathered(k) for k in ("x", "v", "w")}
    out["hist"] = _histories(sim)
    out["ledger"] = sim.energy_balance()
    out["lid"] = walls[5].point.copy()
    out["rebuilds"] = sim.rebuilds
    return sim, out


def _rel(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


def test_a_linear_scene_with_walls_runs_the_same_on_any_number_of_ranks():
    steps = 1000
    sim, here = _run(comm, steps)
    assert comm.allreduce(sim.n_own) == 224 and (comm.size == 1 or sim.n_own < 224)
    one = None
    if comm.rank == 0:
        _, one = _run(MPI.COMM_SELF, steps)
        # 1,000 steps of a dynamic scene: roundoff from the sums' order grows, but stays below 1e-10
        for k in ("x", "v", "w"):
            assert _rel(here[k], one[k]) < 1e-10, k
        assert here["hist"].keys() == one["hist"].keys() and len(one["hist"]) > 10
        h1 = np.array([one["hist"][k] for k in one["hist"]])
        h2 = np.array([here["hist"][k] for k in one["hist"]])
        assert np.array_equal(h1[:, -1], h2[:, -1]) and _rel(h2[:, :-1], h1[:, :-1]) < 1e-10
        for k in ("energy", "work", "dissipated", "created", "dissipated_contact_tangential"):
            assert abs(here["ledger"][k] - one["ledger"][k]) <= 1e-10 * one["ledger"]["scale"], k
        assert _rel(here["lid"], one["lid"]) < 1e-12 and here["rebuilds"] == one["rebuilds"] > 10
    # one rank against the plain Simulation (which orders its grains otherwise): the same to
    # roundoff grown over the run
    if comm.rank == 0:
        p, law, walls, servos = box_scene()
        ref = Simulation(p, law, walls, servos, **OPTS)
        ref.run(steps)
        by_id = np.argsort(ref.p.ids)
        assert _rel(one["x"], ref.p.x[by_id]) < 1e-9 and _rel(one["v"], ref.p.v[by_id]) < 1e-7
        assert (
            abs(one["ledger"]["created"] - ref.energy_balance()["created"])
            < 1e-9 * ref.energy_balance()["scale"]
        )


R = 50e-6
# the calcarenite's bonds with a softening length 30 times shorter: they break within 1,000 steps
WEAK = SoftRock(u_c_over_d00=0.002)
BONDED_OPTS = dict(local_damping=0.0, safety=0.5, skin=2e-6)


def bonded_bar(graded=False):
    """192 bonded grains (12 x 4 x 4, lattice jittered, radii 0.97-1 R) between two end walls,
    pulled apart along the slabs (start velocities 40,000 /s times x): in steps 15 to 50, 40 %
    of the 464 bonds break, in tension, compression and shear, two grains lose all their
    bonds and lock their spins; the pieces then fly and ring, and the list is rebuilt some
    20 times in 1,000 steps. (Faster or slower
    pulls, or an end wall running in, part the runs sooner: where bonds fail, roundoff grows
    some tenfold in 50 steps.) ``graded``: the grains' length scales grow from 1 to 2 along
    the bar, across the cuts. Returns the grains, walls and bonds (pairs of ids)."""
    rng = np.random.default_rng(5)
    gx, g = R + np.arange(12) * 2 * R, R + np.arange(4) * 2 * R
    x = np.stack(np.meshgrid(gx, g, g, indexing="ij"), -1).reshape(-1, 3) + rng.normal(
        0, 0.01 * R, (192, 3)
    )
    r = R * rng.uniform(0.97, 1.0, len(x))
    v = np.c_[4e4 * (x[:, 0] - x[:, 0].mean()), np.zeros((len(x), 2))] + rng.normal(
        0, 0.01, x.shape
    )
    scales = 1.0 + (x[:, 0] - x[:, 0].min()) / np.ptp(x[:, 0]) if graded else 1.0
    p = Particles(x, r, density=WEAK.density, velocities=v, length_scales=scales)
    walls = [
        Plane([0, 0, 0], [1, 0, 0], name="x0"),
        Plane([gx[-1] + R, 0, 0], [-1, 0, 0], name="x1"),
    ]
    return p, walls, np.argwhere(np.triu(np.linalg.norm(x[:, None] - x[None], axis=2) < 2.1 * R, 1))


def _run_bonded(c, steps, graded=False):
    p, walls, bonds = bonded_bar(graded)
    sim = DistributedSimulation(
        c, p if c.rank == 0 else None, BondDamageLaw(WEAK, restitution=0.5), walls, **BONDED_OPTS
    )
    n_bonds = sim.install_bonds(bonds if c.rank == 0 else None)
    sim.run(steps)
    out = {k: sim.gathered(k) for k in ("x", "v", "w", "flags")}
    out.update(
        hist=_histories(sim),
        ledger=sim.energy_balance(),
        bonds=n_bonds,
        intact=sim.intact_bonds(),
        broken=sim.broken_bonds(),
        rebuilds=sim.rebuilds,
    )
    return sim, out


def _events(ev):
    """Broken bonds as a sorted list of (time, smaller id, larger id, mode)."""
    return sorted(
        (t, min(a, b), max(a, b), m)
        for t, a, b, m in zip(ev["time"], ev["id_i"], ev["id_j"], ev["mode"])
    )


def test_a_bonded_scene_with_breaks_runs_the_same_on_any_number_of_ranks():
    """Bonds across the cuts break on the rank that computes them: the owners' bond counts,
    spin locks and the lock's energy, the events and the ledger come out as on one rank."""
    from femdem.dem import SPIN_LOCKED

    steps = 1000
    _, here = _run_bonded(comm, steps)
    if comm.rank == 0:
        _, one = _run_bonded(MPI.COMM_SELF, steps)
        assert here["bonds"] == one["bonds"] == 464
        broken = one["bonds"] - one["intact"]
        assert 0.3 * one["bonds"] < broken == len(one["broken"]["time"]) and one["rebuilds"] > 10
        assert set(one["broken"]["mode"]) >= {"tension", "compression", "shear"}
        assert (one["flags"] & SPIN_LOCKED).any() and not (one["flags"] & SPIN_LOCKED).all()
        assert here["intact"] == one["intact"] and _events(here["broken"]) == _events(one["broken"])
        assert np.array_equal(here["flags"], one["flags"])
        for k in ("x", "v", "w"):
            assert _rel(here[k], one[k]) < 1e-10, k
        assert here["hist"].keys() == one["hist"].keys()
        h1 = np.array([one["hist"][k] for k in one["hist"]])
        h2 = np.array([here["hist"][k] for k in one["hist"]])
        assert np.array_equal(h1[:, -1], h2[:, -1])
        assert np.all(
            np.abs(h2[:, :-1] - h1[:, :-1]) <= 1e-10 * np.abs(h1[:, :-1]).max(axis=0) + 1e-300
        )
        for k in ("energy", "work", "dissipated_bond", "created"):
            assert abs(here["ledger"][k] - one["ledger"][k]) <= 1e-10 * one["ledger"]["scale"], k
        # one rank against the plain Simulation (its grains in another order)
        p, walls, bonds = bonded_bar()
        ref = Simulation(p, BondDamageLaw(WEAK, restitution=0.5), walls, **BONDED_OPTS)
        ref.install_bonds(bonds)
        ref.run(steps)
        by_id = np.argsort(ref.p.ids)
        assert ref.intact_bonds() == one["intact"] and _events(ref.broken_bonds()) == _events(
            one["broken"]
        )
        assert _rel(one["x"], ref.p.x[by_id]) < 1e-9
        assert (
            abs(one["ledger"]["created"] - ref.energy_balance()["created"])
            < 1e-9 * ref.energy_balance()["scale"]
        )


def test_a_graded_bonded_scene_runs_the_same_on_any_number_of_ranks():
    """Length scales of 1 to 2 along the bar, across the cuts: the ghosts carry their grains'
    scales, so each pair's lengths are the same on whichever rank computes it and the spread
    run is the plain Simulation's. (The ghost width's growth with the largest scale is not
    what this checks: the bar's far field is short beside its ghost width either way.)"""
    steps = 1000
    _, here = _run_bonded(comm, steps, graded=True)
    if comm.rank == 0:
        p, walls, bonds = bonded_bar(graded=True)
        ref = Simulation(p, BondDamageLaw(WEAK, restitution=0.5), walls, **BONDED_OPTS)
        ref.install_bonds(bonds)
        ref.run(steps)
        assert ref.reach == pytest.approx(2.0 * BondDamageLaw(WEAK).interaction_range)
        by_id = np.argsort(ref.p.ids)
        assert 0 < ref.intact_bonds() == here["intact"] < here["bonds"]
        assert _events(ref.broken_bonds()) == _events(here["broken"])
        for k in ("x", "v", "w"):
            assert _rel(here[k], getattr(ref.p, k)[by_id]) < 1e-9, k
        assert (
            abs(here["ledger"]["created"] - ref.energy_balance()["created"])
            < 1e-9 * ref.energy_balance()["scale"]
        )
        # and the scales change the run (the same bar ungraded breaks otherwise)
        _, plain = _run_bonded(MPI.COMM_SELF, steps)
        assert _events(plain["broken"]) != _events(here["broken"])


def test_grains_crossing_the_cuts_are_never_lost_or_doubled():
    """A gas of grains shooting along the slabs between two end walls, the slabs re-cut at
    every rebuild: after every step each grain is owned once, and it and its ghosts carry
    their own radii."""
    rng = np.random.default_rng(9)
    n = 300
    x = np.c_[
        rng.uniform(0.5e-3, 9.5e-3, n),
        rng.uniform(0.5e-3, 2.5e-3, n),
        rng.uniform(0.5e-3, 2.5e-3, n),
    ]
    x = x[np.argsort(x[:, 0])]
    keep = [0]
    for k in range(1, n):  # no initial overlaps
        if np.min(np.linalg.norm(x[keep] - x[k], axis=1)) > 0.45e-3:
            keep.append(k)
    x = x[keep]
    r = np.full(len(x), 0.2e-3) + 0.02e-3 * np.arange(len(x)) / len(x)
    p = Particles(
        x,
        r,
        density=2500.0,
        velocities=np.c_[rng.normal(0, 5.0, len(x)), rng.normal(0, 0.5, (len(x), 2))],
    )
    walls = [
        Plane([0, 0, 0], [1, 0, 0]),
        Plane([10e-3, 0, 0], [-1, 0, 0]),
        Plane([0, 0, 0], [0, 1, 0]),
        Plane([0, 3e-3, 0], [0, -1, 0]),
        Plane([0, 0, 0], [0, 0, 1]),
        Plane([0, 0, 3e-3], [0, 0, -1]),
    ]
    law = LinearLaw(kn=2e3, ks=1e3, mu=0.4, gamma_n=0.0, gamma_t=0.0)
    sim = DistributedSimulation(
        comm,
        p if comm.rank == 0 else None,
        law,
        walls,
        rebalance_every=1,
        skin=2e-5,
        dt="auto",
        safety=0.5,
    )
    total, ids_sum = len(x), len(x) * (len(x) - 1) // 2
    r_of = r.copy()
    rebuilds0 = sim.rebuilds
    mine = set(sim.p.ids[: sim.n_own].tolist())
    arrived = 0
    for step in range(400):
        sim.run(1)
        n_own = sim.n_own
        assert comm.allreduce(n_own) == total, f"step {step}"
        assert comm.allreduce(int(sim.p.ids[:n_own].sum())) == ids_sum, f"step {step}"
        assert np.array_equal(sim.p.r[:n_own], r_of[sim.p.ids[:n_own]])
        assert np.array_equal(sim.p.r[n_own:], r_of[sim.p.ids[n_own:]])  # ghosts too
        now = set(sim.p.ids[:n_own].tolist())
        arrived += len(now - mine)
        mine = now
    # a rebuild, and so a migration, at nearly every step, and the grains did cross the cuts
    assert sim.rebuilds - rebuilds0 > 300 and (comm.size == 1 or comm.allreduce(arrived) > 20)


def test_bad_input_is_refused_by_name_on_every_rank():
    p, law, walls, _ = box_scene()
    with pytest.raises(InputError, match="rank 0 must give"):
        DistributedSimulation(comm, None, law, walls)
    bad = walls[:4] + [Plane([0, 0, 0.3e-3], [0, 0, 1])]  # a floor cutting the lowest layer
    with pytest.raises(InputError, match="overlaps wall"):
        DistributedSimulation(comm, p if comm.rank == 0 else None, law, bad)
    # bonds: a pair far apart (the bar's two ends) is listed on no rank, and ids out of range
    p, walls, bonds = bonded_bar()
    sim = DistributedSimulation(
        comm, p if comm.rank == 0 else None, BondDamageLaw(WEAK), walls, **BONDED_OPTS
    )
    with pytest.raises(InputError, match="particles 0 and 191 .* beyond the law's reach"):
        sim.install_bonds(np.array([[0, 191]]) if comm.rank == 0 else None)
    with pytest.raises(InputError, match="ids in 0..n-1"):
        sim.install_bonds(np.array([[0, 192]]) if comm.rank == 0 else None)
    assert sim.install_bonds(bonds if comm.rank == 0 else None) == 464


def test_a_saved_scene_resumes_bit_for_bit(tmp_path_factory):
    """400 steps, each rank's part saved, 400 more; the scene resumed from the parts runs the
    same 400 steps to the same bits (positions, velocities, histories, ledger, the servo-held
    lid), rebuilds and migrations included. A part that cannot be written, or resuming on
    another number of ranks, is refused on every rank (the latter naming the count saved on)."""
    import os

    folder = comm.bcast(str(tmp_path_factory.mktemp("parts")) if comm.rank == 0 else None, root=0)
    path = os.path.join(folder, "scene.pkl")
    p, law, walls, servos = box_scene()
    sim = DistributedSimulation(comm, p if comm.rank == 0 else None, law, walls, servos, **OPTS)
    sim.run(400)
    rebuilds = sim.rebuilds
    # the last rank's part cannot be written (a folder
    # stands where its file goes): refused on every rank
    from femdem.dem.distributed import rank_file

    taken = os.path.join(folder, "taken.pkl")
    if comm.rank == comm.size - 1:
        os.makedirs(rank_file(taken, comm.rank, comm.size))
    comm.Barrier()
    with pytest.raises(InputError, match=f"rank {comm.size - 1} could not write its part"):
        sim.save(taken)
    assert sim.save(path) > 0
    sim.run(400)
    back = DistributedSimulation.resume(comm, path)
    assert back.steps == 400 and back.rebuilds == rebuilds
    back.run(400)
    assert back.rebuilds > rebuilds + 2  # the resumed steps rebuilt and migrated
    for k in ("x", "v", "w"):
        assert np.array_equal(back.gathered(k), sim.gathered(k)), k
    a, b = _histories(back), _histories(sim)
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in b)
    assert back.energy_balance() == sim.energy_balance()
    assert np.array_equal(back.walls[5].point, sim.walls[5].point)
    if comm.size > 1 and comm.rank == 0:
        with pytest.raises(InputError, match=f"saved on {comm.size} ranks"):
            DistributedSimulation.resume(MPI.COMM_SELF, path)
    comm.Barrier()


def test_a_saved_bonded_scene_resumes_bit_for_bit(tmp_path_factory):
    """The pulled bonded bar saved at step 20, amid its breaks (steps 15 to 50), and resumed:
    the next 300 steps, with their breaks and spin locks, give the same bits as the run that
    went on (the bond counts and events are saved with each rank's part)."""
    import os

    folder = comm.bcast(str(tmp_path_factory.mktemp("bonded")) if comm.rank == 0 else None, root=0)
    path = os.path.join(folder, "bar.pkl")
    p, walls, bonds = bonded_bar()
    sim = DistributedSimulation(
        comm,
        p if comm.rank == 0 else None,
        BondDamageLaw(WEAK, restitution=0.5),
        walls,
        **BONDED_OPTS,
    )
    sim.install_bonds(bonds if comm.rank == 0 else None)
    sim.run(20)
    sim.save(path)
    assert sim.__getstate__()["script"] == {}  # every attribute of a part is in a restart component
    intact = sim.intact_bonds()
    sim.run(300)
    back = DistributedSimulation.resume(comm, path)
    assert back.intact_bonds() == intact
    back.run(300)
    assert back.intact_bonds() == sim.intact_bonds() < intact
    for k in ("x", "v", "w", "flags"):
        assert np.array_equal(back.gathered(k), sim.gathered(k)), k
    a, b = _histories(back), _histories(sim)
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in b)
    assert back.energy_balance() == sim.energy_balance()
    assert _events(back.broken_bonds()) == _events(sim.broken_bonds())


def test_a_running_scene_spread_over_the_ranks_steps_on_as_it_would():
    """``DistributedSimulation.spread(comm, sim)``: a Simulation stepped on rank 0, spread
    amid its breaks (and a linear scene amid its settling, walls and servo moving), steps on
    as the Simulation does: the same breaks and spin locks, positions and ledger to roundoff
    (the sums run in another order; within 1e-9, as one rank against the Simulation above)."""
    import pickle

    p, walls, bonds = bonded_bar()
    scenes = [
        (
            "bonded",
            lambda: Simulation(p, BondDamageLaw(WEAK, restitution=0.5), walls, **BONDED_OPTS),
            30,
            300,
        )
    ]
    q, law, qwalls, servos = box_scene()
    scenes.append(("linear", lambda: Simulation(q, law, qwalls, servos, **OPTS), 300, 300))
    for name, build, before, after in scenes:
        ref = None
        if comm.rank == 0:
            ref = build()
            if name == "bonded":
                ref.install_bonds(bonds)
            ref.run(before)
        copy = pickle.loads(pickle.dumps(ref)) if comm.rank == 0 else None
        spread = DistributedSimulation.spread(comm, copy)
        assert spread.time == comm.bcast(
            ref.time if comm.rank == 0 else None
        ) and spread.n_total == comm.bcast(ref.p.n if comm.rank == 0 else None)
        spread.run(after)
        x = spread.gathered("x")
        ledger, intact, broken = (
            spread.energy_balance(),
            spread.intact_bonds(),
            spread.broken_bonds(),
        )
        flags = spread.gathered("flags")
        if comm.rank == 0:
            ref.run(after)
            by_id = np.argsort(ref.p.ids)
            assert _rel(x, ref.p.x[by_id]) < 1e-9, name
            assert np.array_equal(flags, ref.p.flags[by_id]), name
            bal = ref.energy_balance()
            for k in ("energy", "work", "dissipated", "created"):
                assert abs(ledger[k] - bal[k]) <= 1e-9 * bal["scale"], (name, k)
            if name == "bonded":
                # (most of the breaks come after the spread)
                assert intact == ref.intact_bonds() < 464 - 100
                assert _events(broken) == _events(ref.broken_bonds())
            else:
                assert (
                    np.abs(qwalls[5].point - ref.walls[5].point).max()
                    <= 1e-9 * abs(ref.walls[5].point).max()
                )


@pytest.mark.mpi
def test_the_eigen_step_bound_is_the_same_spread_and_on_one_rank():
    """``step_bound="eigen"`` on a spread scene: the power iteration runs over the ranks (the
    grains' values to their ghosts, the ghosts' sums back to the owners, the products summed)
    from a start drawn per grain id, so the bound equals the one-rank Simulation's to roundoff,
    for the bonded bar (spin springs, walls) and the linear box (walls, servo lid)."""
    p, walls, bonds = bonded_bar()
    q, law, qwalls, servos = box_scene()
    for name, build, spread in (
        (
            "bonded",
            lambda: Simulation(
                p, BondDamageLaw(WEAK), walls, **{**BONDED_OPTS, "step_bound": "eigen"}
            ),
            lambda: DistributedSimulation(
                comm,
                p if comm.rank == 0 else None,
                BondDamageLaw(WEAK),
                walls,
                **{**BONDED_OPTS, "step_bound": "eigen"},
            ),
        ),
        (
            "linear",
            lambda: Simulation(q, law, qwalls, servos, **{**OPTS, "step_bound": "eigen"}),
            lambda: DistributedSimulation(
                comm,
                q if comm.rank == 0 else None,
                law,
                qwalls,
                servos,
                **{**OPTS, "step_bound": "eigen"},
            ),
        ),
    ):
        sim = spread()
        if name == "bonded":
            sim.install_bonds(bonds if comm.rank == 0 else None)
        lam = sim.network_eigenvalue()
        ref = None
        if comm.rank == 0:
            one = build()
            if name == "bonded":
                one.install_bonds(bonds)
            ref = one.network_eigenvalue()
            gersh = (
                Simulation(p, BondDamageLaw(WEAK), walls, **BONDED_OPTS)
                if name == "bonded"
                else Simulation(q, law, qwalls, servos, **OPTS)
            )
            if name == "bonded":
                gersh.install_bonds(bonds)
            assert one.dt_stable > gersh.dt_stable, name
        ref = comm.bcast(ref, root=0)
        assert lam == pytest.approx(ref, rel=1e-10), name
        assert sim.dt_stable == pytest.approx(2.0 / np.sqrt(ref * (1.0 + sim.alpha)), rel=1e-9), (
            name
        )
