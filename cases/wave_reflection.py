"""Reflection at the overlap against wavelength: a pulse from the continuum into a matched
DEM chain (femdem.bench.wave_bar), for each handshake and back-end, with wall time per step.

Run:  .venv/bin/mpirun -n 1 .venv/bin/python cases/wave_reflection.py [--wavelengths 2 4 6 10 20 40]
Writes results/wave_reflection/summary.json and wave_reflection.png. Last line printed:
R(10h) bridging/fem: <value> layer/fem: <value> bridging/fdm: <value> layer/fdm: <value>
(the bridging handshake is not built yet: its entries read n/a).
Only the continuum -> DEM direction is measured so far.
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from femdem.bench.wave_bar import reflection  # noqa: E402
from femdem.io.case import Case  # noqa: E402
from femdem.io.history import write_summary  # noqa: E402

case = Case("wave_reflection", __doc__.splitlines()[0])
case.parser.add_argument("--wavelengths", type=float, nargs="+", default=[2, 4, 6, 10, 20, 40],
                         help="central wavelengths in units of h")
case.parser.add_argument("--backends", nargs="+", choices=["fem", "fdm"], default=["fem", "fdm"])
case.parser.add_argument("--n-sub", type=int, default=1, help="DEM steps per continuum step")
args = case.parse()
if min(args.wavelengths) <= 0:
    case.parser.error("--wavelengths must be positive")

rows = []
for backend in args.backends:
    for lam in args.wavelengths:
        R, ledger, wall = reflection(lam, args.n_sub, backend, "layer", comm=case.comm)
        rows.append({"handshake": "layer", "backend": backend, "wavelength_h": lam, "R": R,
                     "ledger_rel_error": ledger, "wall_per_step_s": wall})
        case.print(f"layer/{backend:3s} lambda = {lam:5.1f} h  R = {R:.4e}  ledger {ledger:+.1e}  "
                   f"{1e3 * wall:.2f} ms/step")

if case.rank == 0:
    write_summary(case.path("summary.json"), {"n_sub": args.n_sub, "rows": rows})
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5, 4))
    for backend in args.backends:
        rs = [r for r in rows if r["backend"] == backend]
        ax.loglog([r["wavelength_h"] for r in rs], [max(r["R"], 1e-12) for r in rs], "o-", label=f"layer/{backend}")
    ax.set_xlabel("central wavelength / h")
    ax.set_ylabel("reflected / incident energy")
    ax.legend()
    fig.tight_layout()
    fig.savefig(case.path("wave_reflection.png"), dpi=120)


def at10(backend):
    rs = [r["R"] for r in rows if r["backend"] == backend and r["wavelength_h"] == 10]
    return f"{rs[0]:.4e}" if rs else "n/a"


case.print(f"R(10h) bridging/fem: n/a layer/fem: {at10('fem')} bridging/fdm: n/a layer/fdm: {at10('fdm')}")
