"""The continuum contract: every check here runs over every registered back-end.

Each back-end has one adapter below that builds its meshes for the shared scenes and reads
the two things the interface does not expose (the nodal point-load total, the weights). A
new back-end is one adapter and one entry in ADAPTERS; its own options stay in its own file.
"""

import functools

import numpy as np
import pytest
import waves
from mpi4py import MPI

from femdem.continuum import BACKENDS, backend_class, make, register
from femdem.continuum.base import Continuum, Solved
from femdem.continuum.bcs import BoundaryCondition
from femdem.continuum.fdm import FDMContinuum
from femdem.continuum.fdm_grid import annulus_grid, box_grid, graded, sphere_shell_grid
from femdem.continuum.fem import FEMContinuum
from femdem.errors import InputError
from meshes import load, prism, sphere_cavity, thick_cylinder

COMM = MPI.COMM_WORLD
E, NU = 1.0e9, 0.3
FACES = ["x0", "x1", "y0", "y1", "z0", "z1"]
GRAD = np.array([[1e-3, 2e-3, -1e-3], [0.5e-3, -2e-3, 1e-3], [3e-3, 1e-3, 0.5e-3]])
LAME_BCS = [
    ("traction", "inner", 1e6),
    ("roller", "xsym", 0),
    ("roller", "ysym", 1),
    ("roller", "bottom", 2),
    ("roller", "top", 2),
]


def affine(x):
    return (GRAD @ x) + np.array([[1e-3], [-2e-3], [0.5e-3]])


def wavy(x):
    return 1e-4 * np.sin(np.pi * x) * np.array([[1.0], [0.5], [0.2]])


@functools.cache
def _mesh(builder, **kw):
    return load(builder.build(comm=COMM, **kw), COMM)


class FEM:
    """dolfinx on gmsh meshes (P1 unless a scene needs P2)."""

    name, output = "fem", "out.xdmf"
    static_rtol = 1e-9  # a direct solve: roundoff

    def cube(self, **kw):
        return FEMContinuum(_mesh(prism, length=1.0, width=1.0, size=0.3), E, NU, **kw)

    def other_cube(self, **kw):
        return FEMContinuum(_mesh(prism, length=1.0, width=1.0, size=0.5), E, NU, **kw)

    def lame(self, level):
        return FEMContinuum(
            _mesh(thick_cylinder, a=1.0, b=2.0, size=0.2 / 2**level), E, NU, bcs=LAME_BCS
        )

    def bar(self, length, h, **kw):
        return FEMContinuum(_mesh(prism, length=length, width=h, size=h), E, NU, **kw)

    def cavity(self, a, p):
        return FEMContinuum(
            _mesh(sphere_cavity, a=a, b=12 * a, size=0.2, growth=0.2, order=2),
            E,
            NU,
            degree=2,
            solver="iterative",
            rtol=1e-10,
            bcs=[
                ("traction", "cavity", p),
                ("roller", "xsym", 0),
                ("roller", "ysym", 1),
                ("roller", "zsym", 2),
            ],
        )

    @staticmethod
    def point_load_total(c):
        return COMM.allreduce(c._point_vec().array.reshape(-1, 3).sum(axis=0), op=MPI.SUM)

    @staticmethod
    def weights(c):
        return c.w.x.array.copy()

    @staticmethod
    def total_mass(c):
        return COMM.allreduce(float(c.mass.array.sum())) / 3.0  # (three dofs a node)


class FDM:
    """Our FLAC-style grid (graded, so that no scene is a uniform special case)."""

    name, output = "fdm", "out.vts"
    static_rtol = 1e-6  # relaxation to a ratio of 1e-9

    def cube(self, **kw):
        g = box_grid(
            np.linspace(0, 1, 5), np.array([0, 0.2, 0.5, 1.0]), np.linspace(0, 1, 4) ** 1.3
        )
        return FDMContinuum(g, E, NU, comm=COMM, **kw)

    def other_cube(self, **kw):
        return FDMContinuum(box_grid(*[np.linspace(0, 1, 3)] * 3), E, NU, comm=COMM, **kw)

    def lame(self, level):
        nr = 4 * 2**level
        return FDMContinuum(
            annulus_grid(1.0, 2.0, 0.25, nr, 2 * nr, 1), E, NU, bcs=LAME_BCS, comm=COMM
        )

    def bar(self, length, h, **kw):
        # eight zones per pulse width (at four, lumped-mass dispersion slows the pulse by 1.3 %)
        g = box_grid(
            graded(0.0, length, int(round(length / h * 2))), np.array([0.0, h]), np.array([0.0, h])
        )
        return FDMContinuum(g, E, NU, comm=COMM, **kw)

    def cavity(self, a, p):
        return FDMContinuum(
            sphere_shell_grid(a, 12 * a, 24, 8, ratio=1.12),
            E,
            NU,
            bcs=[
                ("traction", "inner", p),
                ("roller", "xsym", 0),
                ("roller", "ysym", 1),
                ("roller", "zsym", 2),
            ],
            comm=COMM,
        )

    @staticmethod
    def point_load_total(c):
        return c.f_point.sum(axis=0)

    @staticmethod
    def weights(c):
        return c.w.copy()

    @staticmethod
    def total_mass(c):
        return float(c.mass.sum())


ADAPTERS = {"fem": FEM(), "fdm": FDM()}


@pytest.fixture(params=sorted(ADAPTERS))
def be(request):
    return ADAPTERS[request.param]


def test_every_registered_back_end_has_an_adapter():
    assert set(BACKENDS) == set(ADAPTERS)


# ---------------------------------------------------------------- the interface
def test_the_interface_declares_what_the_coupling_uses(be):
    """Every call the coupling makes is on the interface, and each back-end provides the
    optional mobility diagonal as (n, 3) positive values."""
    for name in (
        "locate",
        "displacement_at",
        "velocity_at",
        "add_point_forces",
        "clear_point_forces",
        "solve",
        "relax",
        "advance",
        "mobility",
        "mobility_diagonal",
        "stable_dt",
        "energy",
        "state",
        "set_state",
        "set_weight",
        "set_fields",
        "write",
    ):
        assert hasattr(Continuum, name), name
    c = be.cube(mode="dynamic")
    assert isinstance(c, backend_class(be.name)) and c.mode == "dynamic" and c.comm is not None
    emb = c.locate(np.array([[0.5, 0.5, 0.5], [0.2, 0.3, 0.9]]))
    d = c.mobility_diagonal(emb, 0.5 * c.stable_dt())
    assert d.shape == (2, 3) and np.all(d > 0)


def test_back_ends_come_from_one_registry():
    assert backend_class("fem") is FEMContinuum and backend_class("fdm") is FDMContinuum
    with pytest.raises(InputError, match="choose one of fdm, fem"):
        make("flac")

    class Echo(FDMContinuum):
        pass

    register("echo", Echo)
    try:
        c = make("echo", box_grid(*[np.linspace(0, 1, 2)] * 3), 1e9, 0.3, comm=COMM)
        assert isinstance(c, Echo)
    finally:
        del BACKENDS["echo"]


# ---------------------------------------------------------------- boundary conditions
@pytest.mark.parametrize(
    "bad, message",
    [
        ([("pinned", "x0")], "unknown kind 'pinned'; kinds are fixed, roller"),
        ([("roller", "x0", 3)], r"roller on 'x0'\) has axis 3; write \(\"roller\", name, axis\)"),
        ([("roller", "x0")], r"has 0 value\(s\)"),
        ([("fixed", "x0", 1.0)], r"has 1 value\(s\); write \(\"fixed\", name\)"),
        ([("traction", "x1", (1.0, 2.0))], r"traction on 'x1'\) has value"),
        ([("traction", "x1", "high")], r"traction on 'x1'\) has value 'high'"),
        ([("displacement", "x0", 0.1)], "needs a function"),
        ([(0, "x0")], "unknown kind 0"),
        (("fixed", "x0"), "wrap it in a list"),
    ],
)
def test_bad_boundary_conditions_are_refused_alike(be, bad, message):
    """One description of the conditions, checked once: both back-ends refuse the same bad
    entries with the same words."""
    with pytest.raises(InputError, match=message):
        be.cube(bcs=bad)


def test_a_boundary_the_mesh_lacks_is_named(be):
    with pytest.raises(InputError, match="'base'"):
        be.cube(bcs=[("fixed", "base")])


def test_conditions_as_records_equal_tuples(be):
    """BoundaryCondition records and tuples describe the same problem."""
    tuples = [
        ("roller", "x0", 0),
        ("roller", "y0", 1),
        ("roller", "z0", 2),
        ("traction", "z1", 1e6),
    ]
    records = [
        BoundaryCondition("roller", "x0", 0),
        BoundaryCondition("roller", "y0", 1),
        BoundaryCondition("roller", "z0", 2),
        BoundaryCondition("traction", "z1", 1e6),
    ]
    pt = np.array([[1.0, 1.0, 1.0]])
    u = []
    for bcs in (tuples, records):
        c = be.cube(bcs=bcs, mode="static")
        c.solve(tol=1e-10)
        u.append(c.displacement_at(c.locate(pt))[0])
    assert np.array_equal(u[0], u[1])
    assert u[0] == pytest.approx([0.3e-3, 0.3e-3, -1e-3], rel=1e-4)


# ---------------------------------------------------------------- statics
def test_patch_affine_field_reproduced(be):
    c = be.cube(bcs=[("displacement", f, affine) for f in FACES])
    res = c.solve(tol=1e-8)
    assert isinstance(res, Solved) and res.ratio <= 1e-8
    pts = np.random.default_rng(0).uniform(0.05, 0.95, (50, 3))
    u = c.displacement_at(c.locate(pts))
    exact = affine(pts.T).T
    assert np.abs(u - exact).max() < 1e-10 * np.abs(exact).max()


def lame_error(c, tol=1e-8):
    """The thick cylinder's (LAME_BCS) largest nodal error in u_r after ``c.solve(tol)``
    (tol None: as the back-end was built), relative to the largest u_r."""
    p, a, b = 1e6, 1.0, 2.0
    G = E / (2 * (1 + NU))
    res = c.solve(tol=tol)
    assert tol is None or res.ratio <= tol
    r = np.linspace(a, b, 21)
    pts = np.c_[r * np.cos(0.6), r * np.sin(0.6), np.full_like(r, 0.125)]
    u = c.displacement_at(c.locate(pts))
    ur = u[:, 0] * np.cos(0.6) + u[:, 1] * np.sin(0.6)
    exact = p * a * a / (b * b - a * a) * ((1 - 2 * NU) * r + b * b / r) / (2 * G)
    return np.abs(ur - exact).max() / exact.max()


def test_lame_cylinder_error_and_rate(be):
    """Nodal error of the thick cylinder under internal pressure: below 1 % on the finest of
    three meshes, falling as h^2."""
    errs = [lame_error(be.lame(level)) for level in range(3)]
    assert errs[-1] < 0.01, errs
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((rates > 1.6) & (rates < 2.6)), (errs, rates)


def test_spherical_cavity(be):
    """Pressure p in a spherical cavity of radius a in a 12a block (octant, free outer faces):
    u_r = p a^3 / (4 G r^2) within 2 % for a <= r <= 3a, on the diagonal, off it and on a
    symmetry axis."""
    p, a = 1e6, 1.0
    G = E / (2 * (1 + NU))
    c = be.cavity(a, p)
    c.solve()
    r = np.linspace(a, 3 * a, 9)
    for d in ([1.0, 1.0, 1.0], [1.0, 0.3, 0.1], [0.0, 0.0, 1.0]):
        d = np.array(d) / np.linalg.norm(d)
        ur = c.displacement_at(c.locate(np.outer(r, d))) @ d
        assert np.abs(ur / (p * a**3 / (4 * G * r**2)) - 1).max() < 0.02, (d, ur)


def test_weight_scales_stiffness_and_output(tmp_path, be):
    """w = 0.5 everywhere halves the stiffness: the displacement under a load doubles."""
    bcs = [("fixed", "x0"), ("traction", "x1", (1e6, 0.0, 0.0))]
    pts = np.random.default_rng(4).uniform(0.1, 1.0, (20, 3))
    full = be.cube(bcs=bcs)
    full.solve(tol=1e-9)
    half = be.cube(bcs=bcs)
    half.set_weight(0.5)
    half.solve(tol=1e-9)
    uf, uh = full.displacement_at(full.locate(pts)), half.displacement_at(half.locate(pts))
    assert np.abs(uh - 2 * uf).max() < be.static_rtol * np.abs(uf).max()
    half.write(str(tmp_path / be.output))
    if COMM.rank == 0:
        assert (tmp_path / be.output).stat().st_size > 500


def test_weights_outside_zero_one_are_refused_alike(be):
    """set_weight refuses w outside [0, 1] on both back-ends (the FDM once clipped it), as
    a number or per zone, and keeps the weights it had."""
    c = be.cube(mode="dynamic")
    c.set_weight(lambda x: 0.25 + 0.5 * x[0])
    kept = be.weights(c)
    assert kept.min() >= 0.25 - 1e-12 and kept.max() > 0.5
    for w in (1.5, -0.1, lambda x: 2.0 * x[0]):
        with pytest.raises(InputError, match=r"set_weight: w must lie in \[0, 1\]"):
            c.set_weight(w)
        assert np.array_equal(be.weights(c), kept)


@pytest.mark.parametrize("kind", ["relax", "solve"])
def test_relax_brings_a_loaded_cube_to_the_same_rest(be, kind):
    """relax() (dynamic) and solve() (static): a unit cube on rollers at x0, y0, z0 under 1 MPa
    on z1 comes to rest at the uniaxial strain p/E (with the Poisson expansion free), and says
    how far it went in the same record on every back-end."""
    bcs = [("roller", "x0", 0), ("roller", "y0", 1), ("roller", "z0", 2), ("traction", "z1", 1e6)]
    c = be.other_cube(rho=2000.0, mode="dynamic" if kind == "relax" else "static", bcs=bcs)
    res = c.relax(tol=1e-8) if kind == "relax" else c.solve(tol=1e-8)
    assert isinstance(res, Solved) and res.ratio <= 1e-8
    assert (
        res.method == "relaxation" if kind == "relax" else res.method in ("lu", "cg", "relaxation")
    )
    assert res.steps > 0 or res.method == "lu"
    u = c.displacement_at(c.locate(np.array([[1.0, 1.0, 1.0]])))[0]
    assert u == pytest.approx([0.3e-3, 0.3e-3, -1e-3], rel=1e-4)


def test_relax_refuses_to_stop_short(be):
    c = be.other_cube(rho=2000.0, mode="dynamic", bcs=[("fixed", "z0"), ("traction", "z1", 1e6)])
    with pytest.raises(RuntimeError, match="not in equilibrium after 50 steps"):
        c.relax(tol=1e-12, max_steps=50)


# ---------------------------------------------------------------- points
def test_located_point_maps(be):
    c = be.cube(mode="dynamic")
    c.set_fields(u=affine)
    pts = np.random.default_rng(1).uniform(0.0, 1.0, (40, 3))
    emb = c.locate(pts)
    assert np.allclose(c.displacement_at(emb), affine(pts.T).T, rtol=0, atol=1e-14)
    f = np.zeros((40, 3))
    f[7] = (1.0, 0.0, 0.0)
    c.add_point_forces(emb, f)
    assert np.allclose(be.point_load_total(c), (1.0, 0.0, 0.0), atol=1e-14)
    with pytest.raises(InputError, match=r"2 point\(s\) lie outside.*1: \[1.5"):
        c.locate(np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5], [0.5, -0.2, 0.5]]))


def test_points_just_outside_are_extrapolated_within_the_pad(be):
    c = be.cube(mode="dynamic")
    c.set_fields(u=affine)
    pts = np.array([[0.5, 0.5, 1.0 + 2e-3], [0.3, 0.6, 0.5], [0.7, -1e-3, 0.2]])
    with pytest.raises(InputError, match=r"2 point\(s\) lie outside"):
        c.locate(pts)
    emb = c.locate(pts, pad=5e-3)
    # P1 and trilinear fields extrapolate an affine field exactly
    assert np.allclose(c.displacement_at(emb), affine(pts.T).T, rtol=0, atol=1e-14)
    with pytest.raises(InputError, match=r"1 point\(s\) lie outside"):
        c.locate(pts, pad=1.5e-3)


def test_embedding_is_kept_while_points_stay_in_their_cells(be):
    c = be.cube(mode="dynamic")
    c.set_fields(u=affine)
    pts = np.random.default_rng(2).uniform(0.1, 0.9, (30, 3))
    emb = c.locate(pts)
    assert not emb.reused
    moved = pts + 1e-9
    again = c.locate(moved, previous=emb)
    assert again.reused and np.array_equal(again.cells, emb.cells)
    assert np.allclose(c.displacement_at(again), affine(moved.T).T, rtol=0, atol=1e-14)
    far = pts.copy()
    far[0] = (0.95, 0.95, 0.95) if np.linalg.norm(pts[0] - 0.95) > 0.3 else (0.05, 0.05, 0.05)
    fresh = c.locate(far, previous=emb)
    assert not fresh.reused
    assert np.allclose(c.displacement_at(fresh), affine(far.T).T, rtol=0, atol=1e-14)


# ---------------------------------------------------------------- dynamics
def test_explicit_step_stability_and_energy(be):
    c = be.cube(rho=2000.0, mode="dynamic")
    c.set_fields(u=wavy)
    dt = c.stable_dt()
    with pytest.raises(InputError, match="exceeds the stable step"):
        c.advance(1.1 * dt)
    c.advance(0.9 * dt)
    e0 = sum(c.energy()[k] for k in ("kinetic", "strain"))
    for _ in range(10_000):
        c.advance(0.9 * dt)
    e = c.energy()
    assert abs(e["kinetic"] + e["strain"] - e0) < 1e-6 * e0


@pytest.mark.parametrize("absorbing", [False, True])
def test_p_wave_speed_and_absorbing_end(be, absorbing):
    """A right-going pulse in a 20 m bar with lateral rollers (1-D strain)."""
    rho, L, h = 2000.0, 20.0, 0.25
    bcs = [("roller", "y0", 1), ("roller", "y1", 1), ("roller", "z0", 2), ("roller", "z1", 2)]
    if absorbing:
        bcs.append(("absorbing", "x1"))
    c = be.bar(L, h, rho=rho, mode="dynamic", bcs=bcs)
    cp = np.sqrt((E * NU / ((1 + NU) * (1 - 2 * NU)) + E / (1 + NU)) / rho)

    def along_x(k):
        return lambda x: np.vstack([waves.pulse(x[0], cp)[k], 0 * x[0], 0 * x[0]])

    c.set_fields(u=along_x(0), v=along_x(1))
    emb = c.locate(np.array([[p, h / 2, h / 2] for p in waves.PROBES]))
    waves.run_and_check(c, cp, 0.5 * c.stable_dt(), emb, absorbing)


def test_state_resumes_bit_for_bit(be):
    def fresh():
        c = be.cube(rho=2000.0, mode="dynamic", damping=50.0)
        c.set_fields(u=wavy)
        return c

    dt = 0.9 * fresh().stable_dt()
    straight, first = fresh(), fresh()
    for _ in range(40):
        straight.advance(dt)
    for _ in range(20):
        first.advance(dt)
    st = first.state()
    again = be.cube(rho=2000.0, mode="dynamic", damping=50.0)
    again.set_state(st)
    for _ in range(20):
        again.advance(dt)
    emb = straight.locate(np.random.default_rng(5).uniform(0.0, 1.0, (25, 3)))
    assert np.array_equal(again.displacement_at(emb), straight.displacement_at(emb))
    assert np.array_equal(again.velocity_at(emb), straight.velocity_at(emb))
    assert again.energy() == straight.energy()
    with pytest.raises(InputError, match="set_state: the state is not from"):
        be.other_cube(mode="dynamic").set_state(st)
    later = {**st, "version": st["version"] + 1}  # (a record of a layout this femdem does not know)
    with pytest.raises(
        InputError,
        match=f"continuum.{st['kind']} record is version {later['version']}, this "
        f"femdem reads version {st['version']}",
    ):
        be.cube(rho=2000.0, mode="dynamic", damping=50.0).set_state(later)


def _spring_frequency(c, emb, k, n):
    """The top angular frequency of point springs k over the continuum's masses: the largest
    eigenvalue of K_s^1/2 G M^-1 G^T K_s^1/2, assembled column by column through the mobility
    (collective; every point is rank 0's)."""
    dt = 0.5 * c.stable_dt()
    sk = np.sqrt(k)[:, None]
    cols = []
    for j in range(3 * n):
        f = np.zeros((k.size, 3))
        if k.size:
            f.flat[j] = 1.0
        cols.append((sk * c.mobility(emb, sk * f, dt) / dt).ravel())
    if COMM.rank:
        return None
    A = np.array(cols).T
    return float(np.sqrt(np.linalg.eigvalsh(0.5 * (A + A.T)).max()))


def test_raise_mass_caps_the_springs_frequency(be):
    """Selective mass scaling (the layer handshake's shell springs on light nodes): after
    raise_mass(omega) the springs' top frequency over the masses is at most omega, the
    masses grew by the kg it reports, the stable step did not shrink, and a cap above the
    springs' frequency adds nothing."""
    c = be.cube(rho=2000.0, mode="dynamic")
    n = 8
    rng = np.random.default_rng(3)
    pts, k = rng.uniform(0.1, 0.9, (n, 3)), 1e10 * rng.uniform(0.5, 2.0, n)
    mine = COMM.rank == 0
    emb = c.locate(pts if mine else np.zeros((0, 3)))
    k = k if mine else np.zeros(0)
    top0, dt0, m0 = _spring_frequency(c, emb, k, n), c.stable_dt(), be.total_mass(c)
    omega = COMM.bcast(0.5 * top0 if mine else None, root=0)
    added, loaded = c.raise_mass(emb, k, omega)
    top1 = _spring_frequency(c, emb, k, n)
    if mine:
        assert 0.3 * omega < top1 <= omega * (1 + 1e-12)
    assert added > 0 and loaded > 0
    assert be.total_mass(c) == pytest.approx(m0 + added, rel=1e-12)
    assert c.stable_dt() >= dt0
    assert c.raise_mass(emb, k, 2.0 * omega) == (0.0, pytest.approx(loaded + added, rel=1e-12))
    with pytest.raises(InputError, match="'omega' must be"):
        c.raise_mass(emb, k, 0.0)


def test_raise_mass_refuses_a_cap_that_overflows_the_masses(be):
    c = be.cube(rho=2000.0, mode="dynamic")
    emb = c.locate(np.array([[0.5, 0.5, 0.5]]) if COMM.rank == 0 else np.zeros((0, 3)))
    k = np.array([1e10]) if COMM.rank == 0 else np.zeros(0)
    m0 = be.total_mass(c)
    with pytest.raises(InputError, match="overflow; cap the frequency near"):
        c.raise_mass(emb, k, 1e-300)
    assert be.total_mass(c) == m0
