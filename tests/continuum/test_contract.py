"""What the coupling relies on, tested once for both back-ends."""

import numpy as np
import pytest
from mpi4py import MPI

from femdem.continuum.fdm import FDMContinuum
from femdem.continuum.fdm_grid import box_grid
from femdem.continuum.fem import FEMContinuum
from femdem.errors import InputError
from meshes import load, prism

GRAD = np.array([[1e-3, 2e-3, -1e-3], [0.5e-3, -2e-3, 1e-3], [3e-3, 1e-3, 0.5e-3]])


def affine(x):
    return (GRAD @ x) + np.array([[1e-3], [-2e-3], [0.5e-3]])


def unit_cube(backend):
    """The unit cube in either back-end, dynamic, holding the affine displacement field."""
    if backend == "fem":
        c = FEMContinuum(load(prism.build(length=1.0, width=1.0, size=0.3, comm=MPI.COMM_WORLD), MPI.COMM_WORLD),
                         1e9, 0.3, mode="dynamic")
        c.u.interpolate(affine)
    else:
        c = FDMContinuum(box_grid(np.linspace(0, 1, 5), np.array([0, 0.2, 0.5, 1.0]), np.linspace(0, 1, 4) ** 1.3),
                         1e9, 0.3, mode="dynamic", comm=MPI.COMM_WORLD)
        c.u[:] = affine(c.grid.x.T).T
    return c


@pytest.mark.parametrize("backend", ["fem", "fdm"])
def test_points_just_outside_are_extrapolated_within_the_pad(backend):
    c = unit_cube(backend)
    pts = np.array([[0.5, 0.5, 1.0 + 2e-3], [0.3, 0.6, 0.5], [0.7, -1e-3, 0.2]])
    with pytest.raises(InputError, match=r"2 point\(s\) lie outside"):
        c.locate(pts)
    emb = c.locate(pts, pad=5e-3)
    # P1 and trilinear fields extrapolate an affine field exactly
    assert np.allclose(c.displacement_at(emb), affine(pts.T).T, rtol=0, atol=1e-14)
    with pytest.raises(InputError, match=r"1 point\(s\) lie outside"):
        c.locate(pts, pad=1.5e-3)


@pytest.mark.parametrize("backend", ["fem", "fdm"])
def test_weights_outside_zero_one_are_refused_alike(backend):
    """set_weight refuses w outside [0, 1] on both back-ends (the FDM once clipped it), as
    a number or per zone, and keeps the weights it had."""
    c = unit_cube(backend)
    weights = (lambda: c.w.x.array.copy()) if backend == "fem" else (lambda: c.w.copy())  # noqa: E731
    c.set_weight(lambda x: 0.25 + 0.5 * x[0])
    kept = weights()
    assert kept.min() >= 0.25 - 1e-12 and kept.max() > 0.5
    for w in (1.5, -0.1, lambda x: 2.0 * x[0]):
        with pytest.raises(InputError, match=r"set_weight: w must lie in \[0, 1\]"):
            c.set_weight(w)
        assert np.array_equal(weights(), kept)


@pytest.mark.parametrize("backend", ["fem", "fdm"])
def test_the_interface_declares_what_the_coupling_uses(backend):
    """Every call the coupling makes is on the interface, and each back-end provides the
    optional mobility diagonal as (n, 3) positive values."""
    from femdem.continuum.base import Continuum
    for name in ("locate", "displacement_at", "velocity_at", "add_point_forces", "clear_point_forces", "solve",
                 "advance", "mobility", "mobility_diagonal", "stable_dt", "energy", "state", "set_state",
                 "set_weight", "write"):
        assert hasattr(Continuum, name), name
    c = unit_cube(backend)
    assert c.mode == "dynamic" and c.comm is not None
    emb = c.locate(np.array([[0.5, 0.5, 0.5], [0.2, 0.3, 0.9]]))
    d = c.mobility_diagonal(emb, 0.5 * c.stable_dt())
    assert d.shape == (2, 3) and np.all(d > 0)


@pytest.mark.parametrize("backend", ["fem", "fdm"])
def test_relax_brings_a_loaded_cube_to_the_same_rest(backend):
    """relax() on both back-ends: a unit cube on rollers at x0, y0, z0 under a traction of
    1 MPa on z1 comes to rest at the uniaxial strain p/E (with the Poisson expansion free)."""
    bcs = [("roller", "x0", 0), ("roller", "y0", 1), ("roller", "z0", 2), ("traction", "z1", 1e6)]
    if backend == "fem":
        c = FEMContinuum(load(prism.build(length=1.0, width=1.0, size=0.5, comm=MPI.COMM_WORLD), MPI.COMM_WORLD),
                         1e9, 0.3, rho=2000.0, mode="dynamic", bcs=bcs)
    else:
        c = FDMContinuum(box_grid(np.linspace(0, 1, 3), np.linspace(0, 1, 3), np.linspace(0, 1, 3)),
                         1e9, 0.3, rho=2000.0, mode="dynamic", bcs=bcs, comm=MPI.COMM_WORLD)
    steps = c.relax(tol=1e-8)
    assert steps > 0
    u = c.displacement_at(c.locate(np.array([[1.0, 1.0, 1.0]])))[0]
    assert u == pytest.approx([0.3e-3, 0.3e-3, -1e-3], rel=1e-4)


def test_back_ends_come_from_one_registry():
    from femdem.continuum import BACKENDS, backend_class, make, register
    assert backend_class("fem") is FEMContinuum and backend_class("fdm") is FDMContinuum
    with pytest.raises(InputError, match="choose one of fdm, fem"):
        make("flac")

    class Echo(FDMContinuum):
        pass

    register("echo", Echo)
    try:
        c = make("echo", box_grid(*[np.linspace(0, 1, 2)] * 3), 1e9, 0.3, comm=MPI.COMM_WORLD)
        assert isinstance(c, Echo)
    finally:
        del BACKENDS["echo"]
