"""The bridging-domain (Arlequin) handshake: the pieces it is built from checked against
independent computations, then the coupled scheme on waves, a patch test, rigid motion,
sub-cycling and the energy ledger."""

import numpy as np
import pytest
from lattices import RHO, D, E, cube, lattice, lattice_sim
from mpi4py import MPI

from femdem.continuum.fdm import FDMContinuum
from femdem.continuum.fdm_grid import box_grid
from femdem.coupling import Coupling, Overlap, box_core
from femdem.errors import InputError
from femdem.reference.wave_bar import reflection

FACES = ["x0", "x1", "y0", "y1", "z0", "z1"]
GRAD = np.array([[-1e-4, 0.2e-4, 0.0], [0.2e-4, -2e-4, 0.1e-4], [0.0, 0.1e-4, -1.5e-4]])


def test_constraint_equals_the_same_impulse_as_an_applied_force():
    """Simulation.constrain after a step is the step with the force m dv / dt applied: same
    state and same ledger (energies, damping, gravity), the impulse's work booked as
    constraint work instead of external work."""
    runs = []
    for way in ("force", "constrain"):
        p = lattice([0, 0, 0], (4, 1, 1), overlap=2e-3)
        p.v[:, 0] = [0.01, -0.02, 0.0, 0.03]
        sim = lattice_sim(p, viscous_damping=50.0, gravity=(0.0, 0.0, -9.81))
        sim.run(5)
        rows = np.array([1, 2])
        dv = np.array([[1e-3, -2e-3, 5e-4], [-1e-3, 0.0, 2e-3]])
        if way == "force":
            p.f_ext[rows] = p.m[rows, None] * dv / sim.dt
            sim.step()
            p.f_ext[:] = 0.0
        else:
            vb = p.v[rows].copy()
            sim.step()
            sim.constrain(rows, dv, vb)
        sim.run(5)
        runs.append((p.x.copy(), p.v.copy(), sim.energy_balance()))
    (xa, va, ba), (xb, vb_, bb) = runs
    assert np.allclose(xa, xb, rtol=0, atol=1e-15) and np.allclose(va, vb_, rtol=1e-12, atol=1e-15)
    for k in ("energy", "dissipated_damping", "work_gravity", "created"):
        assert ba[k] == pytest.approx(bb[k], rel=1e-9, abs=1e-15), k
    assert bb["work_constraint"] == pytest.approx(ba["work_external"], rel=1e-9)


def _box(**kw):
    xs = np.linspace(0.0, 6 * D, 7)
    return FDMContinuum(
        box_grid(xs, xs, xs), E, 0.0, rho=RHO, mode="dynamic", **{"comm": MPI.COMM_WORLD, **kw}
    )


@pytest.mark.parametrize("backend", ["fdm", "fem"])
def test_mobility_is_the_velocity_a_point_force_makes(backend):
    """Continuum.mobility(f) = G (M + dt C)^-1 G^T f dt, checked against two explicit steps
    from the same state with and without the point forces (dashpots and a roller included)."""
    bcs = [("roller", "z0", 2), ("absorbing", "x1")]
    if backend == "fdm":
        make = lambda: _box(bcs=bcs)  # noqa: E731
    else:
        from mpi4py import MPI

        from femdem.continuum.fem import FEMContinuum
        from meshes import load, prism

        mesh = prism.build(length=6 * D, width=6 * D, size=D, structured=True, comm=MPI.COMM_WORLD)

        def make():
            return FEMContinuum(
                load(mesh, MPI.COMM_WORLD), E, 0.0, rho=RHO, mode="dynamic", bcs=bcs
            )

    rng = np.random.default_rng(3)
    pts = rng.uniform(0.0, 6 * D, (7, 3))
    pts[0, 2] = 0.0  # on the roller face
    pts[1, 0] = 6 * D  # on the absorbing face
    f = rng.normal(size=(7, 3))
    dt = 1e-6
    vel = []
    for load_it in (False, True):
        c = make()
        emb = c.locate(pts)
        if load_it:
            c.add_point_forces(emb, f)
        c.advance(dt)
        vel.append(c.velocity_at(emb))
        mob = c.mobility(emb, f, dt)
    assert np.allclose(vel[1] - vel[0], mob, rtol=1e-10, atol=1e-12 * np.abs(mob).max())
    g = rng.normal(size=(7, 3))
    assert np.sum(g * c.mobility(emb, f, dt)) == pytest.approx(
        np.sum(f * c.mobility(emb, g, dt)), rel=1e-10
    )
    assert np.sum(f * mob) > 0


def bridged_block(nf=2, m=2, margin=2, bcs=(), damping=True, backend="fdm", **coupling):
    """nf^3 core grains in a bridging shell m grains thick, in an FDM box ``margin`` zones
    (h = d) beyond the shell; the continuum and the DEM damped at the same mass-proportional
    rate (critical for the box's lowest mode) for dynamic relaxation, or undamped."""
    n = nf + 2 * m + 2 * margin
    rate = np.pi * np.sqrt(E / RHO) / (n * D) if damping else 0.0
    c = cube(n, backend, bcs=bcs, mode="dynamic", damping=rate)
    lo = [margin * D] * 3
    sim = lattice_sim(lattice(lo, (nf + 2 * m,) * 3, overlap=2e-3), viscous_damping=rate)
    ov = Overlap(
        box_core([(margin + m) * D] * 3, [(margin + m + nf) * D] * 3), thickness=m * D, w_min=0.05
    )
    return (
        Coupling(sim, c, ov, handshake="bridging", fit_dt=True, **coupling),
        lattice(lo, (nf + 2 * m,) * 3).x,
        ov,
    )


@pytest.mark.parametrize("backend", ["fdm", "fem"])
def test_patch_affine_field_through_the_bridged_core(backend):
    """Affine u on the box faces, relaxed to rest: the core follows within 1 % of the largest
    displacement. Not exact: the shares (1 - w per grain, the mean per contact) and the zone
    weights do not cancel grain by grain, so the shell carries ghost forces that fall as it
    thickens (measured 0.64 % for a 2-grain core in a 2-grain shell; 0.81 % and 0.46 % for a
    4-grain core in 2- and 3-grain shells; FEM 0.63 % and 0.81 %)."""
    cp, x_ref, ov = bridged_block(
        bcs=[("displacement", f, lambda X: GRAD @ X) for f in FACES], n_sub=1, backend=backend
    )
    cp.relax(tol=1e-8)
    p = cp.sim.p
    x0 = x_ref[p.ids]
    ua = (GRAD @ x0.T).T
    core = ov.in_core(x0)
    assert core.sum() == 8
    assert np.abs((p.x - x0)[core] - ua[core]).max() < 0.01 * np.abs(ua).max()


@pytest.mark.parametrize("n_sub", [1, 5])
@pytest.mark.parametrize("motion", ["translation", "rotation"])
def test_rigid_motion_needs_no_tie_force(motion, n_sub):
    """Both sides set moving rigidly, undamped and unloaded (the rotation with the grains
    spinning along): after 100 continuum steps every grain keeps its velocity in the
    translation, and the multipliers are roundoff for the translation; for the rotation they
    stay below f0 theta (f0 = 20 N pre-compression, theta the angle turned), the force with
    which the fixed in-situ load that balances the pre-compression at the shell fails to
    turn with the grains."""
    V = np.array([0.01, -0.02, 0.015])
    omega = np.array([0.0, 0.0, 0.05]) if motion == "rotation" else np.zeros(3)
    cp, x_ref, _ = bridged_block(damping=False, n_sub=n_sub)
    c, p = cp.c, cp.sim.p
    centre = np.full(3, 5 * D)
    c.v[:] = V + np.cross(omega, c.grid.x - centre)
    p.v[:] = V + np.cross(omega, p.x - centre)
    p.w[:] = omega
    cp.vS = c.velocity_at(cp.emb)
    v0 = p.v[np.argsort(p.ids)].copy()
    cp.run(100)
    f0 = 1e8 * D * 2e-3 * D
    bound = 1e-9 * f0 if motion == "translation" else f0 * float(np.linalg.norm(omega)) * cp.time
    assert np.abs(cp.multipliers()).max() < bound
    if motion == "translation":  # nothing pushes: every grain keeps its velocity
        assert np.abs(p.v[np.argsort(p.ids)] - v0).max() < 1e-9 * np.abs(V).max()


@pytest.mark.parametrize("n_sub", [1, 2, 5, 10])
def test_undamped_block_ledger_and_subcycling(n_sub):
    """A sudden traction on the top face of the undamped bridged block: every sub-cycling
    ratio stays bounded and the coupled ledger closes within 1 % of the energy put in."""
    cp, _, _ = bridged_block(
        bcs=[
            ("traction", "z1", 1e4),
            ("roller", "z0", 2),
            ("roller", "x0", 0),
            ("roller", "y0", 1),
        ],
        damping=False,
        n_sub=n_sub,
    )
    assert cp.n == n_sub
    cp.run(600 // n_sub)
    bal = cp.energy_balance()
    assert np.isfinite(bal["created"]) and bal["continuum_energy"] > 0
    assert abs(bal["relative_error"]) < 0.01, bal


def test_fitted_step_without_n_sub_takes_the_most_dem_steps_the_continuum_holds():
    """fit_dt with n_sub None: the DEM keeps safety x its own stable step and the continuum
    steps once per the most such stable steps its own stable step holds (not once per DEM
    step, as n_sub = 1 would have it)."""
    cp, _, _ = bridged_block(damping=False, n_sub=None)
    dt_c, stable = cp.c.stable_dt(), cp.sim.dt_stable
    n = int(np.floor(dt_c / stable))
    assert n > 1  # (the block's DEM step is several times finer than its zones')
    assert cp.n == n
    assert cp.dt == pytest.approx(0.9 * stable, rel=1e-14)
    assert cp.n * cp.dt <= 0.9 * dt_c
    one, _, _ = bridged_block(damping=False, n_sub=1)
    assert one.n == 1 and one.dt == pytest.approx(cp.dt, rel=1e-14)


@pytest.mark.parametrize("backend", ["fdm", "fem"])
@pytest.mark.parametrize("direction", ["c2d", "d2c"])
def test_bridging_reflects_under_one_percent_at_ten_h(backend, direction):
    """lambda = 10 h through a 4-grain shell: measured R = 0.098 % (FDM) and 0.34 % (FEM)
    continuum -> DEM, 0.085 % and 0.23 % DEM -> continuum; ledger below 1e-6."""
    R, ledger, _ = reflection(10.0, 1, backend, "bridging", direction, comm=MPI.COMM_WORLD)
    assert R < 0.01
    assert abs(ledger) < 1e-5


@pytest.mark.parametrize("direction", ["c2d", "d2c"])
def test_bridging_subcycling_changes_the_reflection_little(direction):
    """n = 1, 2, 5, 10 DEM steps per continuum step at lambda = 10 h (FDM): all stay under
    1 % and within 0.6 % of the incident energy of each other (measured 0.088-0.175 %
    continuum -> DEM, 0.085-0.59 % DEM -> continuum: the finer DEM step changes the chain's
    dispersion against the continuum's)."""
    Rs = [
        reflection(10.0, n, "fdm", "bridging", direction, comm=MPI.COMM_WORLD)[0]
        for n in (1, 2, 5, 10)
    ]
    assert all(0.0 <= R < 0.01 for R in Rs), Rs
    assert max(Rs) - min(Rs) < 0.006, Rs


@pytest.mark.parametrize("direction", ["c2d", "d2c"])
def test_penalty_tie_reflects_under_one_percent_at_ten_h(direction):
    """The penalty option (springs of 0.5 m_d / Dt^2 on the position gap) at lambda = 10 h,
    FDM: measured R = 0.31 % and 0.30 %, against 1.2 % at 0.2 and 19 % at 0.05 (too soft a
    spring lets the grains lag); its springs' energy is in the ledger, which closes."""
    R, ledger, _ = reflection(
        10.0, 1, "fdm", "bridging", direction, tie="penalty", penalty=0.5, comm=MPI.COMM_WORLD
    )
    assert R < 0.01
    assert abs(ledger) < 1e-5


def test_bridging_needs_a_dynamic_continuum():
    xs = np.linspace(0.0, 6 * D, 7)
    c = FDMContinuum(box_grid(xs, xs, xs), E, 0.0, rho=RHO, mode="static", comm=MPI.COMM_WORLD)
    sim = lattice_sim(lattice([D] * 3, (4, 4, 4), overlap=2e-3))
    ov = Overlap(box_core([2 * D] * 3, [4 * D] * 3), thickness=D)
    with pytest.raises(InputError, match="dynamic"):
        Coupling(sim, c, ov, handshake="bridging")
    with pytest.raises(InputError, match="penalty"):
        Coupling(sim, _box(), ov, handshake="bridging", tie="penalty", penalty=2.0)
    with pytest.raises(InputError, match="tie"):
        Coupling(sim, _box(), ov, handshake="bridging", tie="glue")
    m, dt = sim.p.m.copy(), sim.dt
    with pytest.raises(InputError, match="n_sub <= "):
        Coupling(sim, _box(), ov, handshake="bridging", n_sub=1000)
    # left as it was
    assert np.array_equal(sim.p.m, m) and np.all(sim.p.share == 1.0) and sim.dt == dt
    sim.p.flags[0] |= 1
    with pytest.raises(InputError, match="fixed"):
        Coupling(
            sim,
            _box(),
            Overlap(box_core([2 * D] * 3, [4 * D] * 3), thickness=2 * D),
            handshake="bridging",
        )
