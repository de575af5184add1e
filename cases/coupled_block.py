"""A dense DEM block embedded in an elastic box, loaded by a traction on the top face.

The DEM core is a simple-cubic lattice calibrated to the box's modulus (femdem.dem.lattice,
nu = 0), inside a one-grain shell driven by the continuum (the layer handshake). The same
box is then solved as all-continuum; the case compares the settlement of the DEM core's top
and the displacement field outside the shell, and prints the timing breakdown with the
coupling's share.

Run:  .venv/bin/mpirun -n 2 .venv/bin/python cases/coupled_block.py --continuum fdm --handshake layer [--core 4]
Writes results/coupled_block/summary.json and coupled_block.png.
"""

import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from femdem.continuum.fdm import FDMContinuum  # noqa: E402
from femdem.continuum.fdm_grid import box_grid  # noqa: E402
from femdem.coupling import Coupling, Overlap, box_core  # noqa: E402
from femdem.dem import Simulation  # noqa: E402
from femdem.dem.lattice import matched_law, simple_cubic  # noqa: E402
from femdem.io.case import Case  # noqa: E402
from femdem.io.history import write_summary  # noqa: E402

case = Case("coupled_block", __doc__.splitlines()[0])
case.parser.add_argument("--continuum", choices=["fdm"], default="fdm",
                         help="back-end (fem needs a mesh with the core carved out: not yet)")
case.parser.add_argument("--handshake", choices=["layer"], default="layer", help="handshake (bridging: not yet)")
case.parser.add_argument("--core", type=int, default=4, help="free grains per side of the DEM core")
case.parser.add_argument("--margin", type=int, default=2, help="continuum zones between shell and box face")
case.parser.add_argument("--n-sub", type=int, default=100, help="DEM steps per coupled cycle")
case.parser.add_argument("--pressure", type=float, default=1e4, help="top traction, Pa")
args = case.parse()
if args.core < 1 or args.margin < 1:
    case.parser.error("--core and --margin must be at least 1")

E, RHO, D = 1.0e8, 2000.0, 0.01
n = args.core + 2 + 2 * args.margin                    # zones per side, h = d
lo = args.margin * D                                   # lattice corner (shell centres at zone centres)
xs = np.linspace(0.0, n * D, n + 1)
bcs = [("traction", "z1", args.pressure), ("fixed", "z0"), ("roller", "x0", 0), ("roller", "x1", 0),
       ("roller", "y0", 1), ("roller", "y1", 1)]
overlap = Overlap(box_core([lo + D] * 3, [lo + (args.core + 1) * D] * 3), thickness=D)

t0 = time.perf_counter()
cont = FDMContinuum(box_grid(xs, xs, xs), E, 0.0, rho=RHO, bcs=bcs, comm=case.comm)
sim = None
if case.rank == 0:
    p = simple_cubic([lo] * 3, (args.core + 2,) * 3, D, RHO, overlap=2e-3)
    x_ref = p.x.copy()   # by id (the DEM reorders its arrays)
    sim = Simulation(p, matched_law(E, D), local_damping=0.7, skin=0.1 * D)
cp = Coupling(sim, cont, overlap, handshake=args.handshake, n_sub=args.n_sub, comm=case.comm)
cycles = cp.solve_static(tol=1e-7)
t_coupled = time.perf_counter() - t0

# the same box, all continuum (the lattice's modulus is E by construction)
t1 = time.perf_counter()
ref = FDMContinuum(box_grid(xs, xs, xs), E, 0.0, rho=RHO, bcs=bcs, comm=case.comm)
ref.solve()
t_ref = time.perf_counter() - t1

# point evaluation is collective: every rank takes part
x0 = case.comm.bcast(x_ref[sim.p.ids] if case.rank == 0 else None, root=0)
u_ref = ref.displacement_at(ref.locate(x0))
zc = np.linspace(0.0, n * D, 4 * n + 1)
u_line = ref.displacement_at(ref.locate(np.c_[np.full_like(zc, n * D / 2), np.full_like(zc, n * D / 2), zc]))
if case.rank == 0:
    p = sim.p
    u = p.x - x0
    core = overlap.in_core(x0)
    top = core & (x0[:, 2] > x0[core, 2].max() - 1e-9)
    settle, settle_ref = -u[top, 2].mean(), -u_ref[top, 2].mean()
    outside = overlap.depth(ref.grid.x) > overlap.thickness
    diff = np.abs(cont.u[outside] - ref.u[outside]).max() / np.abs(ref.u).max()
    core_err = np.abs(u[core] - u_ref[core]).max() / np.abs(ref.u).max()
    share = 100 * (cp.timers["locate"] + cp.timers["exchange"]) / max(sum(cp.timers.values()), 1e-300)
    summary = {"continuum": args.continuum, "handshake": args.handshake, "core": args.core,
               "grains": int(p.n), "shell_grains": int(cp.S.size), "cycles": cycles,
               "settlement_dem_m": settle, "settlement_continuum_m": settle_ref,
               "settlement_rel_error": settle / settle_ref - 1, "outside_max_rel_diff": diff,
               "core_max_rel_diff": core_err, "wall_coupled_s": t_coupled, "wall_continuum_s": t_ref,
               "timers": cp.timers, "coupling_share_percent": share}
    write_summary(case.path("summary.json"), summary)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    col = core & (np.abs(x0[:, 0] - x0[core, 0].mean()) < 0.6 * D) & (np.abs(x0[:, 1] - x0[core, 1].mean()) < 0.6 * D)
    o = np.argsort(x0[col, 2])
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(-u_line[:, 2], zc, "k-", label="all continuum")
    ax.plot(-u[col][o, 2], x0[col][o, 2], "o", label="DEM core (coupled)")
    ax.set_xlabel("settlement (m)")
    ax.set_ylabel("z (m)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(case.path("coupled_block.png"), dpi=120)
    case.print(cp.timing_report())
    case.print(sim.timing_report())
    case.print(f"coupling share (locate + exchange): {share:.2f} % of the coupled wall time")
    case.print(f"settlement DEM core top {settle:.4e} m, all-continuum {settle_ref:.4e} m, "
               f"relative {settle / settle_ref - 1:+.3%}; field outside the shell differs by {diff:.3%}")
