"""Verification: Chung & Ooi (2011) tests 1-8 with the Hertz-Mindlin law; a table of the
relative errors against the closed-form answers, summary.json and a plot of the oblique
tests over the whole range (sliding and sticking). Run:
  .venv/bin/mpirun -n 1 .venv/bin/python cases/chung_ooi.py
  [--spread-dem]   (under mpirun -n k: each scene's grains spread over the k ranks; the answers
                    are the same to the last bit, and slower: one or two grains per scene)
"""

import numpy as np
from mpi4py import MPI

from femdem.io.case import Case
from femdem.io.history import write_summary
from femdem.reference import chung_ooi as co

case = Case("chung_ooi", __doc__.splitlines()[0], smoke={"quick": True}, comm=MPI.COMM_WORLD)
case.parser.add_argument("--quick", action="store_true", help="fewer points (used by the tests)")
case.parser.add_argument(
    "--spread-dem",
    action="store_true",
    help="spread each scene over the ranks instead of running it on rank 0",
)
args = case.parse()
spread = args.spread_dem and case.comm.size > 1
dem = {"comm": case.comm} if spread else {}  # every rank takes part in every scene then

if spread or case.rank == 0:
    rows = []

    def add(test, label, result):
        for key, val in result.items():
            if isinstance(val, tuple):
                rows.append(
                    {
                        "test": test,
                        "case": label,
                        "quantity": key,
                        "femdem": val[0],
                        "analytical": val[1],
                        "relative_error": co.rel_err(val),
                        "sliding": result.get("sliding"),
                    }
                )

    for mat in ("glass", "limestone"):
        add(1, mat, co.test1(mat, **dem))
    for mat in ("al_alloy", "mg_alloy"):
        add(2, mat, co.test2(mat, **dem))
    es = [0.5] if args.quick else [0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0]
    for mat in ("al_oxide", "cast_iron"):
        for e in es:
            add(3, f"{mat} e={e}", co.test3(mat, e, **dem))
    angles = [60.0] if args.quick else [5.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 85.0]
    t4 = []
    for a in angles:
        r = co.test4(a, **dem)
        add(4, f"{a:g} deg", r)
        t4.append((a, *r["tangential_restitution"]))
    psis = [14.0] if args.quick else [2.0, 5.0, 8.0, 10.0, 14.0, 20.0]
    for mat in ("steel", "polyethylene"):
        for psi in psis:
            add(5, f"{mat} psi1={psi:g}", co.test5(mat, psi, **dem))
    vts = [2.0] if args.quick else [0.2, 0.42, 0.6, 1.0, 2.0, 4.0]
    t6 = []
    for mat in ("al_alloy_6", "nylon"):
        for vt in vts:
            r = co.test6(mat, vt, **dem)
            add(6, f"{mat} Vt={vt:g}", r)
            t6.append((mat, vt, *r["beta"]))
    x, v, w = co.test7(**dem)
    rows.append(
        {
            "test": 7,
            "case": "opposite spins",
            "quantity": "asymmetry",
            "femdem": float(np.abs(v[0] + v[1]).max() + np.abs(w[0] + w[1]).max()),
            "analytical": 0.0,
            "relative_error": float(np.abs(v[0] + v[1]).max()),
            "sliding": None,
        }
    )
    for vt in vts:
        add(8, f"Vt={vt:g}", co.test8(vt, **dem))

# the phase timer, min / max over the ranks when they shared the scenes (collective)
timing = co.TIMER.report(comm=case.comm) if spread else co.TIMER.report()
over_ranks = co.TIMER.over_ranks(case.comm) if spread else None
if case.rank == 0:
    case.print(
        f"{'test':>4} {'case':<26}{'quantity':<24}{'femdem':>12}{'analytical':>12}{'error':>9}"
    )
    for r in rows:
        tag = "" if r["sliding"] in (None, True) else "  (not sliding: formula n/a)"
        case.print(
            f"{r['test']:>4} "
            f"{r['case']:<26}{r['quantity']:<24}{r['femdem']:>12.5g}{r['analytical']:>12.5g}"
            f"{100 * r['relative_error']:>8.3f}%{tag}"
        )
    in_scope = [r for r in rows if r["sliding"] in (None, True)]
    worst = {
        t: max(r["relative_error"] for r in in_scope if r["test"] == t)
        for t in sorted({r["test"] for r in in_scope})
    }
    write_summary(
        case.path("summary.json"),
        {
            "rows": rows,
            "worst_relative_error_by_test": worst,
            "ranks": case.comm.size,
            "dem_spread": spread,
            "timers_s": dict(co.TIMER),
            "timers_over_ranks_s": over_ranks,
        },
    )
    case.print("timing (all the tests' simulations):\n" + timing)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    a = np.array(t4)
    ax[0].plot(a[:, 0], a[:, 1], "ko", label="femdem")
    ax[0].plot(a[:, 0], a[:, 2], "r-", label="sliding formula")
    ax[0].set_xlabel("incidence angle [deg]")
    ax[0].set_ylabel("tangential restitution")
    ax[0].set_ylim(-0.2, 1.05)
    ax[0].set_title("test 4")
    ax[0].legend()
    for mat, mk in (("al_alloy_6", "o"), ("nylon", "s")):
        b = np.array([(t[1], t[2], t[3]) for t in t6 if t[0] == mat])
        ax[1].plot(b[:, 0], b[:, 1], "k" + mk, label=f"femdem {mat}")
    b = np.array([(t[1], t[3]) for t in t6 if t[0] == "al_alloy_6"])
    ax[1].plot(b[:, 0], b[:, 1], "r-", label="sliding formula")
    ax[1].set_xlabel("contact-point speed Vt [m/s]")
    ax[1].set_ylabel("beta")
    ax[1].set_title("test 6")
    ax[1].legend()
    fig.tight_layout()
    fig.savefig(case.path("chung_ooi.png"), dpi=120)
    case.print(
        "worst error in the formulas' range, by test: "
        + " ".join(f"{t}: {100 * e:.2f}%" for t, e in worst.items())
    )
case.comm.Barrier()
