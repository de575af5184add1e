"""Reflection at the overlap against wavelength: a pulse across the overlap between a
continuum bar and a matched DEM chain (femdem.reference.wave_bar), in both directions, for each
handshake and back-end, with wall time per continuum step.

Run:  .venv/bin/mpirun -n 1 .venv/bin/python cases/wave_reflection.py [--wavelengths 2 4 6 10 20 40]
      [--spread-dem]   (under mpirun -n k: the chain spread over the k ranks, slabs along it)
Writes results/wave_reflection/summary.json and wave_reflection.png (R against lambda/h, one
panel per direction) and speed_error.png (wall time per step against R at each lambda).
Last line printed, R at lambda = 10 h, the larger of the two directions:
R(10h) bridging/fem: <value> layer/fem: <value> bridging/fdm: <value> layer/fdm: <value>
"""

from mpi4py import MPI

from femdem.io.arguments import count, number
from femdem.io.case import Case
from femdem.io.history import write_summary
from femdem.reference.wave_bar import reflection
from femdem.timing import Timer

DIRECTIONS = {"c2d": "continuum -> DEM", "d2c": "DEM -> continuum"}

case = Case(
    "wave_reflection",
    __doc__.splitlines()[0],
    smoke={"wavelengths": [10.0], "backends": ["fdm"]},
    comm=MPI.COMM_WORLD,
)
case.parser.add_argument(
    "--wavelengths",
    type=number(float, lo=1.0, hi=200.0, hint="the chain grows with the longest wavelength"),
    nargs="+",
    default=[2, 4, 6, 10, 20, 40],
    help="central wavelengths in units of h",
)
case.parser.add_argument("--backends", nargs="+", choices=["fem", "fdm"], default=["fem", "fdm"])
case.parser.add_argument(
    "--handshakes", nargs="+", choices=["bridging", "layer"], default=["bridging", "layer"]
)
case.parser.add_argument(
    "--directions", nargs="+", choices=list(DIRECTIONS), default=list(DIRECTIONS)
)
case.parser.add_argument(
    "--n-sub", type=count(1, 1000), default=1, help="DEM steps per continuum step"
)
case.parser.add_argument(
    "--shell", type=count(1, 20), default=4, help="bridging shell thickness, grains"
)
case.parser.add_argument(
    "--spread-dem",
    action="store_true",
    help="spread the DEM chain over the ranks instead of running it on rank 0",
)
args = case.parse()

rows = []
timer = Timer()
for backend in args.backends:
    for hs in args.handshakes:
        for direction in args.directions:
            for lam in args.wavelengths:
                R, ledger, wall = reflection(
                    lam,
                    args.n_sub,
                    backend,
                    hs,
                    direction,
                    shell=args.shell,
                    comm=case.comm,
                    timer=timer,
                    spread=args.spread_dem,
                )
                rows.append(
                    {
                        "handshake": hs,
                        "backend": backend,
                        "direction": direction,
                        "wavelength_h": lam,
                        "R": R,
                        "ledger_rel_error": ledger,
                        "wall_per_step_s": wall,
                    }
                )
                case.print(
                    f"{hs:8s}/{backend} {direction}  lambda = {lam:5.1f} h  R = {R:.4e}  "
                    f"ledger {ledger:+.1e}  {1e3 * wall:.3f} ms/step"
                )


def curve(hs, backend, direction):
    return [
        r
        for r in rows
        if (r["handshake"], r["backend"], r["direction"]) == (hs, backend, direction)
    ]


def at10(hs, backend):
    rs = [
        r["R"]
        for r in rows
        if r["handshake"] == hs and r["backend"] == backend and r["wavelength_h"] == 10
    ]
    return (f"{max(rs):.4e}" if rs else "n/a"), (max(rs) if rs else None)


spread = timer.over_ranks(case.comm)  # collective
case.print("timing (all runs; min / max over ranks):\n" + timer.report(comm=case.comm))
if case.rank == 0:
    r10 = {f"{hs}/{be}": at10(hs, be)[1] for hs in args.handshakes for be in args.backends}
    write_summary(
        case.path("summary.json"),
        {
            "n_sub": args.n_sub,
            "shell_grains": args.shell,
            "ranks": case.comm.size,
            "dem_spread": bool(args.spread_dem and case.comm.size > 1),
            "R_10h_worst_direction": r10,
            "rows": rows,
            "timers_s": dict(timer),
            "timers_over_ranks_s": spread,
        },
    )
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        1, len(args.directions), figsize=(5 * len(args.directions), 4), squeeze=False
    )
    for ax, direction in zip(axes[0], args.directions):
        for hs in args.handshakes:
            for backend in args.backends:
                rs = curve(hs, backend, direction)
                ax.loglog(
                    [r["wavelength_h"] for r in rs],
                    [max(r["R"], 1e-12) for r in rs],
                    "o-" if hs == "bridging" else "s--",
                    label=f"{hs}/{backend}",
                )
        ax.axhline(0.01, color="grey", lw=0.8)
        ax.set_xticks(
            sorted(set(args.wavelengths)), [f"{w:g}" for w in sorted(set(args.wavelengths))]
        )
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_title(DIRECTIONS[direction])
        ax.set_xlabel("central wavelength / h")
        ax.set_ylabel("reflected / incident energy")
        ax.legend()
    fig.tight_layout()
    fig.savefig(case.path("wave_reflection.png"), dpi=120)
    fig, ax = plt.subplots(figsize=(5, 4))
    for hs in args.handshakes:
        for backend in args.backends:
            rs = [r for r in rows if r["handshake"] == hs and r["backend"] == backend]
            ax.loglog(
                [max(r["R"], 1e-12) for r in rs],
                [1e3 * r["wall_per_step_s"] for r in rs],
                "o" if hs == "bridging" else "s",
                label=f"{hs}/{backend}",
            )
    ax.set_xlabel("reflected / incident energy")
    ax.set_ylabel("wall time per continuum step, ms")
    ax.legend()
    fig.tight_layout()
    fig.savefig(case.path("speed_error.png"), dpi=120)

case.print(
    "R(10h) "
    + " ".join(
        f"{hs}/{be}: {at10(hs, be)[0]}"
        for hs, be in [("bridging", "fem"), ("layer", "fem"), ("bridging", "fdm"), ("layer", "fdm")]
    )
)
