"""A dense DEM block embedded in an elastic box, loaded by a traction on the top face.

The DEM core is a simple-cubic lattice calibrated to the box's modulus (femdem.dem.lattice,
nu = 0). With the layer handshake a one-grain shell is driven by a quasi-static continuum
(cycles of DEM steps and continuum solves); with the bridging handshake the lattice and the
continuum overlap in a shell ``--shell`` grains thick and the damped coupled system is
relaxed to rest (dynamic relaxation). The same box is then solved as all-continuum on the
same back-end; the case compares the settlement of the DEM core's top and the displacement
field outside the shell, and prints the timing breakdown with the coupling's share.

Run:  .venv/bin/mpirun -n 2 .venv/bin/python cases/coupled_block.py --continuum fdm|fem --handshake
layer|bridging [--core 4]
      [--spread-dem]   (the DEM spread over the ranks too, each rank handing over its own shell
      grains)
Writes results/coupled_block/summary.json and coupled_block.png.
"""

import time

import numpy as np
from mpi4py import MPI

from femdem.continuum.fdm import FDMContinuum
from femdem.continuum.fdm_grid import box_grid
from femdem.coupling import Coupling, Overlap, box_core
from femdem.dem import Simulation
from femdem.dem.distributed import DistributedSimulation
from femdem.dem.lattice import matched_law, simple_cubic
from femdem.io.arguments import count, positive
from femdem.io.case import Case
from femdem.io.history import write_summary

case = Case(
    "coupled_block",
    __doc__.splitlines()[0],
    smoke={"core": 2, "margin": 1, "n_sub": 50},
    comm=MPI.COMM_WORLD,
)
case.parser.add_argument("--continuum", choices=["fdm", "fem"], default="fdm", help="back-end")
case.parser.add_argument(
    "--handshake", choices=["layer", "bridging"], default="layer", help="handshake"
)
case.parser.add_argument(
    "--core", type=count(1, 60), default=4, help="free grains per side of the DEM core"
)
case.parser.add_argument(
    "--shell", type=count(1, 10), default=2, help="bridging shell thickness, grains (layer: 1)"
)
case.parser.add_argument(
    "--margin", type=count(1, 30), default=2, help="continuum zones between shell and box face"
)
case.parser.add_argument(
    "--n-sub",
    type=count(1, 100_000),
    default=None,
    help="DEM steps per continuum step/cycle (default: 100 for layer, 1 for bridging)",
)
case.parser.add_argument(
    "--pressure",
    type=positive(
        hi=1e6,
        hint="at 1e6 Pa the strain p/E is already 1 %, the "
        "edge of the small strains the comparison is made in",
    ),
    default=1e4,
    help="top traction (compression), Pa",
)
case.parser.add_argument(
    "--spread-dem",
    action="store_true",
    help="spread the DEM over the ranks (slabs along x) instead of running it on rank 0",
)
args = case.parse()
bridging = args.handshake == "bridging"
m = args.shell if bridging else 1
n_sub = args.n_sub or (1 if bridging else 100)

E, RHO, D = 1.0e8, 2000.0, 0.01
n = args.core + 2 * m + 2 * args.margin  # zones per side, h = d
L = n * D
lo = args.margin * D  # lattice corner (grain centres at zone centres)
bcs = [
    ("traction", "z1", args.pressure),
    ("fixed", "z0"),
    ("roller", "x0", 0),
    ("roller", "x1", 0),
    ("roller", "y0", 1),
    ("roller", "y1", 1),
]
overlap = Overlap(
    box_core([lo + m * D] * 3, [lo + (args.core + m) * D] * 3), thickness=m * D, w_min=0.05
)
rate = np.pi * np.sqrt(E / RHO) / L  # critical for the box's lowest mode


def continuum(mode, damping=0.0):
    if args.continuum == "fdm":
        xs = np.linspace(0.0, L, n + 1)
        return FDMContinuum(
            box_grid(xs, xs, xs),
            E,
            0.0,
            rho=RHO,
            bcs=bcs,
            mode=mode,
            damping=damping,
            comm=case.comm,
        )
    from femdem.continuum.fem import FEMContinuum
    from meshes import load, prism

    mesh = load(prism.build(length=L, width=L, size=D, structured=True, comm=case.comm), case.comm)
    return FEMContinuum(mesh, E, 0.0, rho=RHO, bcs=bcs, mode=mode, damping=damping)


t0 = time.perf_counter()
cont = continuum("dynamic", rate) if bridging else continuum("static")
sim = None
p = simple_cubic([lo] * 3, (args.core + 2 * m,) * 3, D, RHO, overlap=2e-3)
x_ref = p.x.copy()  # by id (the DEM reorders its arrays)
options = dict(skin=0.1 * D, **({"viscous_damping": rate} if bridging else {"local_damping": 0.7}))
if args.spread_dem and case.comm.size > 1:
    sim = DistributedSimulation(
        case.comm, p if case.rank == 0 else None, matched_law(E, D), axis=0, **options
    )
elif case.rank == 0:
    sim = Simulation(p, matched_law(E, D), **options)
cp = Coupling(
    sim, cont, overlap, handshake=args.handshake, n_sub=n_sub, fit_dt=bridging, comm=case.comm
)
cycles = cp.relax(tol=1e-8) if bridging else cp.solve_static(tol=1e-7)
t_coupled = time.perf_counter() - t0

# the same box, all continuum (the lattice's modulus is E by construction)
t1 = time.perf_counter()
ref = continuum("static")
ref.solve()
t_ref = time.perf_counter() - t1

# point evaluation is collective: every rank takes part (the grains by id, gathered when spread)
grains = sim.scene_particles() if cp.spread else sim.p if case.rank == 0 else None
x0 = case.comm.bcast(x_ref[grains.ids] if case.rank == 0 else None, root=0)
u_ref = ref.displacement_at(ref.locate(x0))
zc = np.linspace(0.0, L, 4 * n + 1)
u_line = ref.displacement_at(
    ref.locate(np.c_[np.full_like(zc, L / 2), np.full_like(zc, L / 2), zc])
)
g = np.stack(np.meshgrid(*[np.linspace(0.0, L, n + 1)] * 3, indexing="ij"), -1).reshape(-1, 3)
far = g[overlap.depth(g) > overlap.thickness + 1e-9 * D]  # grid points outside the shell
u_far, u_far_ref = cont.displacement_at(cont.locate(far)), ref.displacement_at(ref.locate(far))
report = (
    cp.timing_report(comm=case.comm)
    if cp.spread
    else cp.timing_report()
    if case.rank == 0
    else None
)
if case.rank == 0:
    p = grains
    u = p.x - x0
    core = overlap.in_core(x0)
    top = core & (x0[:, 2] > x0[core, 2].max() - 1e-9)
    settle, settle_ref = -u[top, 2].mean(), -u_ref[top, 2].mean()
    scale = np.abs(u_far_ref).max()
    diff = np.abs(u_far - u_far_ref).max() / scale
    core_err = np.abs(u[core] - u_ref[core]).max() / scale
    share = (
        100 * (cp.timers["exchange"] + cp.timers["multipliers"]) / max(cp.timers.total(), 1e-300)
    )
    summary = {
        "continuum": args.continuum,
        "handshake": args.handshake,
        "core": args.core,
        "shell": m,
        "n_sub": cp.n,
        "ranks": case.comm.size,
        "dem_spread": bool(cp.spread),
        "grains": int(p.n),
        "shell_grains": int(cp.n_shell),
        "shell_fraction": cp.n_shell / p.n,
        "steps_or_cycles": cycles,
        "settlement_dem_m": settle,
        "settlement_continuum_m": settle_ref,
        "settlement_rel_error": settle / settle_ref - 1,
        "outside_max_rel_diff": diff,
        "core_max_rel_diff": core_err,
        "wall_coupled_s": t_coupled,
        "wall_continuum_s": t_ref,
        "timers": cp.timers,
        "coupling_share_percent": share,
    }
    write_summary(case.path("summary.json"), summary)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    col = (
        core
        & (np.abs(x0[:, 0] - x0[core, 0].mean()) < 0.6 * D)
        & (np.abs(x0[:, 1] - x0[core, 1].mean()) < 0.6 * D)
    )
    o = np.argsort(x0[col, 2])
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(-u_line[:, 2], zc, "k-", label="all continuum")
    ax.plot(-u[col][o, 2], x0[col][o, 2], "o", label="DEM core (coupled)")
    ax.set_xlabel("settlement (m)")
    ax.set_ylabel("z (m)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(case.path("coupled_block.png"), dpi=120)
    case.print(report)
    case.print(
        f"coupling share (exchange, incl. locating, + multipliers): {share:.2f} % of the coupled "
        "time, "
        f"shell {cp.n_shell} of {p.n} grains ({cp.n_shell / p.n:.0%})"
        + (f", the DEM spread over {case.comm.size} ranks" if cp.spread else "")
    )
    case.print(
        f"settlement DEM core top {settle:.4e} m, all-continuum {settle_ref:.4e} m, "
        f"relative {settle / settle_ref - 1:+.3%}; field outside the shell differs by {diff:.3%}"
    )
