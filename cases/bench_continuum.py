"""Benchmark: speed against error of the continuum back-ends on the Lame problem (a thick
cylinder a = 1, b = 2 under inner pressure, plane strain, quarter symmetry).

Back-ends and modes: FEM static direct (MUMPS), FEM static iterative (CG + GAMG), FEM
explicit relaxed to a static state, FDM explicit relaxed to a static state, each at several
resolutions. Writes results/bench_continuum/summary.json and bench_continuum.png (error
against wall time, log-log, one curve each), bench_continuum.csv (one row per back-end, mode
and resolution) and the phase timer (continuum: building, solves and relaxation; exchange:
locating the check points and interpolating there); the last line printed is
`zone-steps/s: <FDM throughput on one thread> fem-resolve: <s per repeated solve on the largest
mesh>`. Run: .venv/bin/mpirun -n 1 .venv/bin/python cases/bench_continuum.py [--levels 4] (--smoke:
one level, a small throughput grid)
"""

import time

import numpy as np
from mpi4py import MPI

from femdem.continuum.fdm import FDMContinuum
from femdem.continuum.fdm_grid import annulus_grid
from femdem.continuum.fem import FEMContinuum
from femdem.io.arguments import count, number
from femdem.io.case import Case
from femdem.io.history import History, write_summary
from femdem.timing import Timer
from meshes import load, thick_cylinder

case = Case("bench_continuum", __doc__.splitlines()[0], comm=MPI.COMM_WORLD)
case.parser.add_argument(
    "--levels", type=count(1, 8), default=4, help="number of resolutions (each halves h)"
)
case.parser.add_argument(
    "--h0",
    type=number(
        float,
        lo=0.01,
        hi=1.0,
        hint="the cylinder is 1 m thick and 0.25 m tall; 0.01 m makes some 3.5e6 tetrahedra",
    ),
    default=0.2,
    help="coarsest FEM element size, m",
)
case.parser.add_argument(
    "--smoke", action="store_true", help="the smallest run (one level, a small throughput grid)"
)
args = case.parse()
if args.smoke:
    args.levels = 1
# the finest mesh the machine holds in minutes: some 3.5e6 tetrahedra of the 0.59 m^3 quarter
H_MIN = 0.01
if args.h0 / 2 ** (args.levels - 1) < H_MIN:
    case.parser.error(
        f"--h0 {args.h0:g} with --levels {args.levels} makes a finest element of "
        f"{args.h0 / 2 ** (args.levels - 1):.3g} m, under {H_MIN:g} m (some "
        f"{6 * 0.589 / (args.h0 / 2 ** (args.levels - 1)) ** 3:.2g} tetrahedra); give fewer "
        "--levels or a larger --h0."
    )
timer = Timer()

E, NU, P, A, B, H = 1e9, 0.3, 1e6, 1.0, 2.0, 0.25
G = E / (2 * (1 + NU))
BCS = [
    ("traction", "inner", P),
    ("roller", "xsym", 0),
    ("roller", "ysym", 1),
    ("roller", "bottom", 2),
    ("roller", "top", 2),
]
r = np.linspace(A, B, 21)
PTS = np.c_[r * np.cos(0.6), r * np.sin(0.6), np.full_like(r, H / 2)]
EXACT = P * A * A / (B * B - A * A) * ((1 - 2 * NU) * r + B * B / r) / (2 * G)


def error(c):
    t0 = time.perf_counter()
    u = c.displacement_at(c.locate(PTS))
    timer["exchange"] += time.perf_counter() - t0
    ur = u[:, 0] * np.cos(0.6) + u[:, 1] * np.sin(0.6)
    return float(np.abs(ur - EXACT).max() / EXACT.max())


rows = []
for lev in range(args.levels):
    h = args.h0 / 2**lev
    md = load(thick_cylinder.build(A, B, H, size=h, comm=case.comm), case.comm)
    for mode, solver in (("direct", "direct"), ("iterative", "iterative"), ("explicit", None)):
        t0 = time.perf_counter()
        if mode == "explicit":
            c = FEMContinuum(md, E, NU, rho=2000.0, mode="dynamic", bcs=BCS)
            steps = c.relax(tol=1e-6).steps
        else:
            c = FEMContinuum(md, E, NU, solver=solver, rtol=1e-10, bcs=BCS)
            c.solve()
            steps = 1
        t1 = time.perf_counter()
        resolve = None
        if mode != "explicit":
            c.solve()
            resolve = time.perf_counter() - t1
        timer["continuum"] += time.perf_counter() - t0
        rows.append(
            {
                "backend": "fem",
                "mode": mode,
                "h": h,
                "dofs": 3 * case.comm.allreduce(c.n_owned),
                "error": error(c),
                "wall_s": t1 - t0,
                "resolve_s": resolve,
                "steps": steps,
            }
        )
        case.print(
            f"fem {mode:<9} h={h:.4f} dofs={rows[-1]['dofs']:>7} error={rows[-1]['error']:.3e} "
            f"wall={rows[-1]['wall_s']:.3f}s"
            + (f" re-solve={resolve:.4f}s" if resolve else f" steps={steps}")
        )
    nr = int(round((B - A) / h))
    c = FDMContinuum(
        annulus_grid(A, B, H, nr, int(round(np.pi / 2 * 1.5 * A / h)) + 1, 1),
        E,
        NU,
        rho=2000.0,
        bcs=BCS,
        comm=case.comm,
    )
    t0 = time.perf_counter()
    steps = c.solve(tol=1e-6).steps
    t1 = time.perf_counter()
    timer["continuum"] += t1 - t0
    rows.append(
        {
            "backend": "fdm",
            "mode": "explicit",
            "h": h,
            "dofs": 3 * c.grid.n_nodes,
            "zones": c.grid.n_zones,
            "error": error(c),
            "wall_s": t1 - t0,
            "steps": steps,
            "zone_steps_per_s": c.grid.n_zones * steps / (t1 - t0),
        }
    )
    case.print(
        f"fdm explicit  h={h:.4f} zones={c.grid.n_zones:>7} error={rows[-1]['error']:.3e} "
        f"wall={rows[-1]['wall_s']:.3f}s steps={steps}"
    )

# FDM throughput on one thread, on the largest grid, for the comparison with FLAC3D's figure
zone_rate = None
if case.rank == 0:
    import numba

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    g = annulus_grid(A, B, H, 16, 24, 2) if args.smoke else annulus_grid(A, B, H, 64, 96, 4)
    # rank 0 alone: the grid's own communicator (the default, COMM_WORLD, would wait for
    # the other ranks in every step)
    c = FDMContinuum(g, E, NU, rho=2000.0, mode="dynamic", bcs=BCS, comm=MPI.COMM_SELF)
    c.advance(0.5 * c.stable_dt())
    rates = []
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(50):
            c.advance(0.5 * c.stable_dt())
        rates.append(g.n_zones * 50 / (time.perf_counter() - t0))
        timer["continuum"] += time.perf_counter() - t0
    zone_rate = float(np.median(rates))
    numba.set_num_threads(threads)
zone_rate = case.comm.bcast(zone_rate, root=0)
fem_resolve = [x["resolve_s"] for x in rows if x["backend"] == "fem" and x["mode"] == "direct"][-1]
spread = timer.over_ranks(case.comm)
case.print(timer.report(wall=case.elapsed(), comm=case.comm))

if case.rank == 0:
    hist = History(case.path("bench_continuum.csv"))
    for x in rows:
        hist.record(
            fem=x["backend"] == "fem",
            mode=("direct", "iterative", "explicit").index(x["mode"]),
            h=x["h"],
            dofs=x["dofs"],
            error=x["error"],
            wall_s=x["wall_s"],
            steps=x["steps"],
        )
    hist.close()
    write_summary(
        case.path("summary.json"),
        {
            "rows": rows,
            "fdm_zone_steps_per_s_one_thread": zone_rate,
            "fem_direct_resolve_s_largest": fem_resolve,
            "flac3d_vendor_zone_steps_per_s": 1.7e6,
            "timers_s": dict(timer),
            "timers_over_ranks_s": spread,
        },
    )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    for be, mode, mk in (
        ("fem", "direct", "o-"),
        ("fem", "iterative", "s-"),
        ("fem", "explicit", "^-"),
        ("fdm", "explicit", "d-"),
    ):
        sel = [x for x in rows if x["backend"] == be and x["mode"] == mode]
        ax.loglog([x["wall_s"] for x in sel], [x["error"] for x in sel], mk, label=f"{be} {mode}")
    ax.set_xlabel("wall time [s]")
    ax.set_ylabel("max relative error of u_r")
    ax.set_title("Lame cylinder: error against wall time")
    ax.legend()
    fig.tight_layout()
    fig.savefig(case.path("bench_continuum.png"), dpi=120)
case.print(f"zone-steps/s: {zone_rate:.4g} fem-resolve: {fem_resolve:.4g}")
