"""The coupled static bar: a continuum bar (h = d) held at x = 0 and joined to a matched DEM
chain that carries a compressive end load F on its last grain. Linear elements and the
chain both carry a uniform stress exactly, so the tip displacement F x_tip / (E A) (x_tip
the last grain's centre, A = d^2) is reached to roundoff by the discretisations, and any
error is the handshake's. The static state is reached by dynamic relaxation: the same
mass-proportional damping rate on both sides."""

import math

import numpy as np

from ..coupling import Coupling, Overlap, halfspace_core
from ..dem import Simulation
from ..dem.lattice import matched_law, simple_cubic
from .wave_bar import RHO, D, E, bar_continuum


def static_bar(
    backend="fdm",
    handshake="layer",
    n_sub=1,
    n_cont=20,
    n_dem=20,
    shell=4,
    force=1.0,
    tol=1e-9,
    comm=None,
):
    """A bar of ``n_cont`` zones and ``n_dem`` free grains (h = d = 0.01 m) under an end load
    ``force`` (N), relaxed to ``tol``. Returns (tip displacement / (F x_tip / (E A)) - 1, the
    continuum steps the relaxation took)."""
    if comm is None:
        raise ValueError(
            "static_bar: pass comm= (the ranks that run the scene together, e.g. MPI.COMM_WORLD)."
        )
    t_sh = (shell if handshake == "bridging" else 1) * D
    xc = n_cont * D
    L = xc + n_dem * D  # the chain's far end
    c0 = math.sqrt(E / RHO)
    rate = 2.0 * (math.pi * c0 / (2.0 * L))  # critical for the fundamental fixed-free mode
    c, _ = bar_continuum(backend, n_cont, comm, extra_bcs=[("roller", "x0", 0)], damping=rate)
    grains = simple_cubic([xc - t_sh, 0, 0], (n_dem + int(round(t_sh / D)), 1, 1), D, RHO)
    tip = int(np.argmax(grains.x[:, 0]))
    x_tip = float(grains.x[tip, 0])
    sim = None
    if comm.rank == 0:
        grains.f_ext[tip, 0] = -force
        sim = Simulation(grains, matched_law(E, D), skin=0.1 * D, viscous_damping=rate)
    cp = Coupling(
        sim,
        c,
        Overlap(halfspace_core([xc, 0, 0], [1, 0, 0]), thickness=t_sh, w_min=0.05),
        handshake=handshake,
        n_sub=n_sub,
        fit_dt=True,
        comm=comm,
    )
    steps = cp.relax(tol=tol, every=50)
    u_tip = comm.bcast(
        float(sim.p.x[sim.p.index_of([tip])[0], 0] - x_tip) if comm.rank == 0 else None, root=0
    )
    exact = -force * x_tip / (E * D * D)
    return u_tip / exact - 1.0, steps
