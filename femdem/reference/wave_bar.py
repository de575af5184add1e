"""The coupled wave-reflection scene: a continuum bar (h = d) joined end to end to a matched
DEM chain (femdem.dem.lattice), a Gaussian pulse sent across the overlap from the continuum
into the DEM ("c2d") or back ("d2c"). Lateral faces on rollers and nu = 0 make both sides
one-dimensional with the same impedance, so whatever energy stays on the sending side once
the pulse has crossed is made by the handshake (docs/theory.md, section 4).

Geometry: the continuum spans 0 <= x <= xc, the DEM core is x > xc; the shell is one grain
(layer) or ``shell`` grains (bridging) on the continuum side of xc, h = d, grain centres at
zone centres. The chain is pre-compressed (contacts never open under the pulse) and its far
grain is fixed (it holds the pre-compression)."""

import math
import time

import numpy as np

from ..coupling import Coupling, Overlap, halfspace_core
from ..dem import Simulation
from ..dem.distributed import DistributedSimulation
from ..dem.lattice import matched_law, simple_cubic
from ..dem.particles import FIXED

E, RHO, D = 1.0e8, 2000.0, 0.01  # Pa, kg/m^3, m (h = d)


def bar_continuum(backend, nc, comm, extra_bcs=(), damping=0.0):
    """A dynamic continuum bar of nc zones (h = d, cross-section d x d, lateral rollers) and
    its node coordinates."""
    rollers = [
        ("roller", "y0", 1),
        ("roller", "y1", 1),
        ("roller", "z0", 2),
        ("roller", "z1", 2),
        *extra_bcs,
    ]
    if backend == "fdm":
        from ..continuum.fdm import FDMContinuum
        from ..continuum.fdm_grid import box_grid

        c = FDMContinuum(
            box_grid(np.linspace(0, nc * D, nc + 1), [0, D], [0, D]),
            E,
            0.0,
            rho=RHO,
            mode="dynamic",
            bcs=rollers,
            damping=damping,
            comm=comm,
        )
        return c, c.grid.x
    from meshes import load, prism

    from ..continuum.fem import FEMContinuum

    c = FEMContinuum(
        load(prism.build(length=nc * D, width=D, size=D, structured=True, comm=comm), comm),
        E,
        0.0,
        rho=RHO,
        mode="dynamic",
        bcs=rollers,
        damping=damping,
    )
    return c, c.V.tabulate_dof_coordinates()


def _dem_pulse_energy(p, x_ref, kn, core):
    """Kinetic + spring energy of the pulse in the DEM core grains (J), about the
    pre-compressed rest state (x_ref), for the x-chain."""
    order = np.argsort(x_ref[p.ids, 0])
    idx = order[core[p.ids[order]]]
    u = p.x[idx, 0] - x_ref[p.ids[idx], 0]
    return 0.5 * float(np.sum(p.m[idx] * p.v[idx, 0] ** 2)) + 0.5 * kn * float(
        np.sum(np.diff(u) ** 2)
    )


def reflection(
    wavelength,
    n_sub=1,
    backend="fdm",
    handshake="layer",
    direction="c2d",
    shell=4,
    w_min=0.05,
    comm=None,
    timer=None,
    spread=False,
    **coupling,
):
    """Send a Gaussian displacement pulse exp(-(s/w)^2) across the overlap, w = lambda / (pi sqrt 2)
    so that its strain spectrum peaks at the central ``wavelength`` lambda (in units of h).
    ``direction`` "c2d" (continuum into DEM) or "d2c"; ``shell`` grains in the bridging shell;
    further keywords go to Coupling (e.g. tie="penalty"); ``timer``: a femdem.timing.Timer
    that the DEM, the continuum and the coupling book their phases into; ``spread``: the chain
    spread over the ranks of ``comm`` in slabs along it (on one rank, the plain Simulation).
    Returns (reflected / incident energy, coupled-ledger relative error, wall s per continuum
    step)."""
    if comm is None:
        raise ValueError(
            "reflection: pass comm= (the ranks that run the scene together, e.g. MPI.COMM_WORLD)."
        )
    if direction not in ("c2d", "d2c"):
        raise ValueError(f"reflection: direction must be 'c2d' or 'd2c', got {direction!r}")
    w = wavelength * D / (math.pi * math.sqrt(2.0))
    t_sh = (shell if handshake == "bridging" else 1) * D
    run = 4 * w + 5 * D  # pulse centre to its clear edge
    travel = 2 * run + t_sh  # how far the pulse moves
    if direction == "c2d":
        x0 = max(25 * D, run)  # the pulse starts clear of x = 0
        xc = math.ceil((x0 + run + t_sh) / D) * D
        nd = int(math.ceil((travel + 3 * w) / D)) + 30  # the fixed end's echo comes back too late
    else:
        xc = math.ceil((travel + 3 * w) / D) * D + 25 * D  # x = 0's echo comes back too late
        x0 = xc + run
        nd = int(math.ceil((t_sh + 2 * run) / D)) + 3
    nc = int(round(xc / D))
    c0 = math.sqrt(E / RHO)
    c, X = bar_continuum(backend, nc, comm)
    law = matched_law(E, D)
    sim = None
    lo = [xc - t_sh, 0, 0]
    grains = simple_cubic(lo, (nd, 1, 1), D, RHO, overlap=2e-3)
    x_ref = grains.x.copy()
    grains.flags[np.argmax(grains.x[:, 0])] |= FIXED
    options = dict(skin=0.1 * D, **({"timer": timer} if timer is not None else {}))
    spread = spread and comm.size > 1
    if spread:
        sim = DistributedSimulation(
            comm, grains if comm.rank == 0 else None, law, axis=0, **options
        )
    elif comm.rank == 0:
        sim = Simulation(grains, law, **options)
    ov = Overlap(halfspace_core([xc, 0, 0], [1, 0, 0]), thickness=t_sh, w_min=w_min)
    cp = Coupling(
        sim,
        c,
        ov,
        handshake=handshake,
        n_sub=n_sub,
        fit_dt=True,
        comm=comm,
        timer=timer,
        **coupling,
    )
    dtc = cp.n * cp.dt
    sign = 1.0 if direction == "c2d" else -1.0  # +1: right-going
    amp = 1e-7  # m, well inside the pre-compression

    def pulse(xs, t):
        s = xs - x0 - sign * c0 * t
        return amp * np.exp(-((s / w) ** 2)), sign * c0 * 2 * s / w**2 * amp * np.exp(
            -((s / w) ** 2)
        )

    if direction == "c2d":
        g, _ = pulse(X[:, 0], 0.0)
        _, v = pulse(X[:, 0], -dtc / 2)  # velocities live at t - dt/2
        if backend == "fdm":
            c.u[:, 0], c.v[:, 0] = g, v
        else:
            n = c.n_nodes
            c.u.x.array.reshape(-1, 3)[:n, 0] = g[:n]
            c.v.x.array.reshape(-1, 3)[:n, 0] = v[:n]
        cp.uS, cp.vS = c.displacement_at(cp.emb), c.velocity_at(cp.emb)
    elif spread or comm.rank == 0:
        p = sim.p
        # (a spread chain: this rank's grains, then its ghosts follow)
        n = sim.n_own if spread else p.n
        g, _ = pulse(x_ref[p.ids[:n], 0], 0.0)
        _, v = pulse(x_ref[p.ids[:n], 0], -cp.dt / 2)
        p.x[:n, 0] = x_ref[p.ids[:n], 0] + g
        p.v[:n, 0] = v
        sim.grains_moved()
        sim.reset_ledger()
    core = ov.in_core(x_ref)

    def sender():
        if direction == "c2d":
            e = c.energy()
            return e["kinetic"] + e["strain"]
        # (collective when spread)
        p = sim.scene_particles() if spread else sim.p if comm.rank == 0 else None
        return comm.bcast(
            _dem_pulse_energy(p, x_ref, law.params[0], core) if comm.rank == 0 else None, root=0
        )

    cp.step()
    e0 = sender()
    t0 = time.perf_counter()
    while cp.time < travel / c0:  # until the pulse is clear of the shell
        cp.step()
    wall = (time.perf_counter() - t0) / max(cp.steps - 1, 1)
    return sender() / e0, cp.energy_balance()["relative_error"], wall
