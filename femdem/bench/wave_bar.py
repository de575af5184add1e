"""The coupled wave-reflection scene: a continuum bar (h = d) joined end to end to a matched
DEM chain (femdem.dem.lattice), a right-going Gaussian pulse sent from the continuum into
the DEM. Lateral faces on rollers and nu = 0 make both sides one-dimensional with the same
impedance, so whatever energy stays in the continuum once the pulse has crossed is made by
the handshake (PHYSICS.md section 3)."""

import math
import time

import numpy as np

from ..coupling import Coupling, Overlap, halfspace_core
from ..dem import Simulation
from ..dem.lattice import matched_law, simple_cubic

E, RHO, D = 1.0e8, 2000.0, 0.01   # Pa, kg/m^3, m (h = d)


def _continuum(backend, nc, comm):
    rollers = [("roller", "y0", 1), ("roller", "y1", 1), ("roller", "z0", 2), ("roller", "z1", 2)]
    if backend == "fdm":
        from ..continuum.fdm import FDMContinuum
        from ..continuum.fdm_grid import box_grid
        c = FDMContinuum(box_grid(np.linspace(0, nc * D, nc + 1), [0, D], [0, D]), E, 0.0, rho=RHO,
                         mode="dynamic", bcs=rollers, comm=comm)
        return c, c.grid.x
    from meshes import load, prism
    from ..continuum.fem import FEMContinuum
    c = FEMContinuum(load(prism.build(length=nc * D, width=D, size=D, comm=comm), comm), E, 0.0, rho=RHO,
                     mode="dynamic", bcs=rollers)
    return c, c.V.tabulate_dof_coordinates()


def reflection(wavelength, n_sub=1, backend="fdm", handshake="layer", comm=None):
    """Send a Gaussian displacement pulse exp(-(x/w)^2) into the DEM, w = lambda / (pi sqrt 2)
    so that its strain spectrum peaks at the central ``wavelength`` lambda (in units of h).
    Returns (reflected / incident energy, coupled-ledger relative error, wall s per continuum step)."""
    from mpi4py import MPI
    comm = comm or MPI.COMM_WORLD
    w = wavelength * D / (math.pi * math.sqrt(2.0))
    x0 = max(25 * D, 4 * w + 5 * D)                       # the pulse starts clear of x = 0
    nc = int(math.ceil((x0 + 4 * w + 5 * D) / D))
    nd = int(math.ceil(12 * w / D)) + 30                  # the DEM end's echo comes back too late
    xc = nc * D
    c0 = math.sqrt(E / RHO)
    c, X = _continuum(backend, nc, comm)
    sim = None
    if comm.rank == 0:
        sim = Simulation(simple_cubic([xc - D, 0, 0], (nd, 1, 1), D, RHO, overlap=2e-3), matched_law(E, D),
                         skin=0.1 * D)
        # n_sub DEM steps per continuum step: the DEM step follows from the continuum's
        sim.set_dt(0.9 * min(sim.dt_stable, c.stable_dt() / n_sub))
    cp = Coupling(sim, c, Overlap(halfspace_core([xc, 0, 0], [1, 0, 0]), thickness=D), handshake=handshake,
                  n_sub=n_sub, comm=comm)
    dtc = cp.n * cp.dt
    s = X[:, 0] - x0
    g = 1e-7 * np.exp(-(s / w) ** 2)                                   # m, well inside the pre-compression
    sv = s + c0 * dtc / 2                                              # velocities live at t - dt/2
    v = c0 * 2 * sv / w**2 * 1e-7 * np.exp(-(sv / w) ** 2)
    if backend == "fdm":
        c.u[:, 0], c.v[:, 0] = g, v
    else:
        n = c.n_nodes
        c.u.x.array.reshape(-1, 3)[:n, 0] = g[:n]
        c.v.x.array.reshape(-1, 3)[:n, 0] = v[:n]
    cp.uS, cp.vS = c.displacement_at(cp.emb), c.velocity_at(cp.emb)
    cp.step()
    e = c.energy()
    e0 = e["kinetic"] + e["strain"]
    t0 = time.perf_counter()
    while cp.time < (xc - x0 + 4 * w + 5 * D) / c0:   # until the pulse is well inside the DEM
        cp.step()
    wall = (time.perf_counter() - t0) / max(cp.steps - 1, 1)
    e = c.energy()
    return (e["kinetic"] + e["strain"]) / e0, cp.energy_balance()["relative_error"], wall
