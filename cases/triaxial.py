"""Triaxial compression of bonded Maastricht calcarenite at several confinements.

The paper's Fig. 3: a bonded sample (porosity 0.52, the calibration of docs/theory.md; floating
grains removed after bonding) is consolidated by servo-controlled walls to each
confinement, then shortened at a constant axial strain rate with the lateral wall under
servo control; at low confinement the deviatoric stress softens after its peak, at high
confinement it hardens. The sample is the paper's upright cylinder, --size mm across and
twice as tall (1.2 x 2.4 mm), between frictionless platens inside a cylindrical wall, with
the authors' grain-wall contacts (--walls plain: the grains' own unbonded contact);
--shape prism gives a square prism between six plane walls instead.
Writes results/triaxial/: history_<confinement>[_<rate>].csv, triaxial.png, rate_study.png
(with the rate study), summary.json (peaks, softening index (peak - final)/peak, the
confinement where it falls to 0.05, bond breakage, coordination numbers, inertial numbers).
Run:  .venv/bin/mpirun -n 2 .venv/bin/python cases/triaxial.py [--confinements 0.2,1,2.5,5]
The rate study (on by default; --no-rate-study runs --rate alone) halves the rate from
--rate, per confinement, until the peak q changes by under 3 % of itself and the softening
index by under 0.03 (it is a fraction of the peak already), down to --min-rate; each
confinement's finest rate gives its row. The defaults run the last halving of the study
that chose them (RATE to MIN_RATE below), so their summary holds the evidence. A study checkpointed
with
--checkpoint-every can be resumed with a lower --min-rate: the confinements not yet
converged go on halving.
Under mpirun -n k the confinements are shared over the ranks (rank r takes the r-th, the
(r+k)-th, ...), each rank with a DEM of its own, and rank 0 gathers them and writes the
summary and figure: each row is the computation one rank alone makes with the same number of
threads (the pair chunks follow the thread count, so other thread counts differ in roundoff,
which a sample's failure amplifies).
With --spread-dem every confinement runs in turn on all the ranks, its DEM spread over them
(DistributedSimulation): the way to a sample too big for one machine.
With --checkpoint-every N each rank's runs are saved to <out>/checkpoint.pkl (rank 0) or
checkpoint_rank<r>.pkl every N steps (and on SIGTERM or Ctrl-C, which then stop it); the same
command with --resume continues it bit for bit. With --spread-dem each rank saves its part of
the cell beside checkpoint.pkl (checkpoint.pkl.<set>.rank<r>of<k>), and the run resumes on as
many ranks.
"""

import argparse
import time

import numpy as np
from mpi4py import MPI

from femdem.errors import InputError
from femdem.io.arguments import number, positive
from femdem.io.case import Case
from femdem.io.history import History, write_summary
from femdem.problems.element_tests import (
    WALLS,
    CylinderCell,
    TriaxialCell,
    add_rock_options,
    check_cylinder,
    check_sample_size,
    rock_from,
    rock_sample,
    roughness,
    run_hours,
    softening_index,
    triaxial,
)

# the rate study on the default sample (README): halving 200 -> 12.5/s, peak q and softening
# index converged at 1, 2.5 and 5 MPa by 25/s; at 0.2 MPa neither did (the peak still -3.3 % from
# 25 to 12.5/s, the softening index wandering 0.29-0.41, less than two samples differ); a
# default run is the 50 -> 25/s halving, its evidence in the summary
RATE, MIN_RATE = 50.0, 25.0
case = Case(
    "triaxial",
    __doc__.splitlines()[0],
    smoke={
        "size": 0.6,
        "strain": 0.015,
        "rate": 800.0,
        "confinements": "0.5,2.5",
        "rate_study": False,
    },
    comm=MPI.COMM_WORLD,
)
case.parser.add_argument(
    "--size",
    type=positive(hi=100.0),
    default=1.2,
    help="sample diameter (prism: width), mm; height 2x",
)
case.parser.add_argument("--shape", choices=("cylinder", "prism"), default="cylinder")
case.parser.add_argument(
    "--walls",
    choices=WALLS,
    default=None,
    help="grain-wall contacts: the authors' (cylinder default) or the grains' own (prism default)",
)
case.parser.add_argument(
    "--confinements", default="0.2,1,2.5,5", help="confining stresses, MPa, comma-separated"
)
case.parser.add_argument(
    "--strain",
    type=number(float, lo=0.0, hi=0.5, lo_open=True, hint="shortening positive, e.g. 0.1"),
    default=0.1,
    help="final axial strain",
)
case.parser.add_argument(
    "--rate",
    type=number(float, lo=0.1, hi=1e4, hint="slower takes days; faster is not quasi-static"),
    default=RATE,
    help="axial strain rate, 1/s (the first of a rate study)",
)
case.parser.add_argument(
    "--rate-study",
    action=argparse.BooleanOptionalAction,
    default=True,
    help="halve the rate until peak q and softening converge (--no-rate-study: --rate alone)",
)
case.parser.add_argument(
    "--min-rate",
    type=number(float, lo=0.1, hi=1e4, hint="slower takes days"),
    default=MIN_RATE,
    help="the rate study's lowest rate, 1/s",
)
case.parser.add_argument(
    "--no-far-field", action="store_true", help="drop the far-field interaction"
)
case.parser.add_argument(
    "--spread-dem",
    action="store_true",
    help="under mpirun -n k, run each confinement on all k ranks with its DEM spread over them",
)
add_rock_options(case.parser)
case.add_checkpoint_options()
args = case.parse()
MAX_INERTIAL = 1e-2  # above it a test is not quasi-static (GDR MiDi's dense-flow bound)
try:
    confinements = [float(c) * 1e6 for c in args.confinements.split(",")]
except ValueError:
    raise InputError(
        "triaxial: --confinements must be numbers in MPa separated by commas, got "
        f"'{args.confinements}'."
    ) from None
if (
    not confinements
    or not all(0 < c <= 100e6 for c in confinements)
    or any(b <= a for a, b in zip(confinements, confinements[1:]))
):
    raise InputError(
        f"triaxial: --confinements must be increasing numbers in (0, 100] MPa, e.g. 0.2,1,2.5; got "
        f"'{args.confinements}'."
    )
walls = args.walls or ("authors" if args.shape == "cylinder" else "plain")
rock, law_options = rock_from(args)
L = args.size * 1e-3
if args.shape == "cylinder":
    check_cylinder(rock, L, "triaxial: --size")
grains = check_sample_size(
    rock,
    L * L * 2 * L * (np.pi / 4 if args.shape == "cylinder" else 1.0),
    args.porosity,
    "triaxial",
    "a larger --scale or a smaller --size",
)
# the largest inertial number is at the first (fastest) rate and the lowest confinement
d_mean = float(np.interp(50.0, *rock.sizes()))  # the median grain before the sample exists
I_first = args.rate * d_mean * np.sqrt(rock.density / confinements[0])
if I_first > MAX_INERTIAL:
    raise InputError(
        f"triaxial: --rate {args.rate:g}/s at {confinements[0] / 1e6:g} MPa gives an inertial "
        "number "
        f"{I_first:.3g} > {MAX_INERTIAL:g} (not quasi-static); lower --rate to at most "
        f"{args.rate * MAX_INERTIAL / I_first:.3g}/s or raise the lowest confinement."
    )
if args.rate_study and not 0 < args.min_rate < args.rate:
    raise InputError(
        f"triaxial: --min-rate must lie in (0, --rate = {args.rate:g}); got {args.min_rate:g}."
    )
# a run of more than an hour says so before it starts (then runs): every rate of the study, at
# the worst (no early convergence), the confinements shared over the ranks or each spread
rates = [args.rate]
while args.rate_study and rates[-1] / 2 >= args.min_rate * (1 - 1e-12):
    rates.append(rates[-1] / 2)
per_rank = (
    len(confinements) / (0.8 * case.comm.size)
    if args.spread_dem
    else -(-len(confinements) // case.comm.size)
)
hours = run_hours(rock, grains, args.strain, rates, per_rank)
if hours > 1.0:
    case.print(
        f"triaxial: this run is estimated at up to {hours:.1f} h ({grains:.3g} grains, "
        f"{len(confinements)} "
        f"confinement(s) at {len(rates)} rate(s) from {rates[0]:g}/s, {case.comm.size} rank(s) at "
        "one thread's "
        "rate); to shorten it: a smaller --size, a larger --scale, a higher --min-rate or "
        "--no-rate-study, "
        f"fewer --confinements, or more ranks. Use --checkpoint-every for a run this long."
    )
cell_options = {"far_field": not args.no_far_field, "walls": walls, **law_options}
Cell = CylinderCell if args.shape == "cylinder" else TriaxialCell
size = [L, L, 2 * L]

comm = case.comm
spread = args.spread_dem and comm.size > 1
mine = confinements if spread else confinements[comm.rank :: comm.size]  # this rank's share
if spread:
    cell_options["comm"] = comm
shape = "cylinder" if args.shape == "cylinder" else "box"
if comm.rank == 0:  # generated once (and cached) before the other ranks read it
    sample = rock_sample(rock, size, args.porosity, args.seed, args.samples, shape=shape)
    case.print(
        f"sample: {args.shape} {len(sample.r)} grains, porosity {sample.porosity:.4f}, "
        f"{len(sample.bonds)} "
        f"bonds ({sample.meta.get('floating_removed', 0)} floating grains removed); "
        f"{len(confinements)} "
        + (
            f"each with its DEM spread over {comm.size} ranks"
            if args.spread_dem and comm.size > 1
            else f"confinements over {comm.size} rank(s)"
        )
    )
case.wait()
if comm.rank != 0:
    sample = rock_sample(rock, size, args.porosity, args.seed, args.samples, shape=shape)


def converged(study):
    """The last two runs of a rate study agree: peak q within 3 % and softening index within
    0.03."""
    if len(study) < 2:
        return False
    a, b = study[-2]["row"], study[-1]["row"]
    return (
        abs(b["q_peak"] - a["q_peak"]) < 0.03 * abs(b["q_peak"])
        and abs(b["softening_index"] - a["softening_index"]) < 0.03
    )


if mine:
    ckpt, saved = case.checkpoints(
        "checkpoint.pkl" if comm.rank == 0 or spread else f"checkpoint_rank{comm.rank}.pkl"
    )
    if saved is not None and ("parts" in saved) != spread:
        raise InputError(
            "triaxial: --resume with other options than the checkpointed run's (--spread-dem "
            "differs); give the same ones."
        )
    # the whole run's state: each confinement's runs (one per rate), and the test under way (spread:
    # every rank's own, whose cell holds its part of the DEM, saved as its part of a set)
    run = (
        (saved["part"] if spread else saved)
        if saved is not None
        else {"args": vars(args), "studies": {}, "test": None}
    )

    def save(steps):
        if spread:
            ckpt.write_parts(comm, {"args": vars(args)} if comm.rank == 0 else None, run, steps)
        else:
            ckpt.write(run, steps)

    def offer_save(steps):
        if spread:
            ckpt.offer_parts(comm, {"args": vars(args)} if comm.rank == 0 else None, run, steps)
        else:
            ckpt.offer(run, steps)

    # a finished rate study may be resumed with a lower --min-rate: the unconverged
    # confinements go on
    def same(a):
        return {
            k: v
            for k, v in a.items()
            if k not in ("resume", "checkpoint_every", "quiet", "min_rate")
        }

    if saved and same(run["args"]) != same(vars(args)):
        raise InputError(
            "triaxial: --resume with other options than the checkpointed run's; give the same ones."
        )

    def done_steps():
        return sum(e["row"]["steps"] for st in run["studies"].values() for e in st)

    for s3 in mine:
        study = run["studies"].setdefault(s3, [])
        while not study or (
            args.rate_study
            and not converged(study)
            and study[-1]["row"]["rate"] / 2 >= args.min_rate
        ):
            rate = args.rate / 2 ** len(study)
            # the test under way at the checkpoint, when it is this one
            test = (
                run["test"]
                if run["test"] is not None and run["test"].get("for") == (s3, rate)
                else None
            )
            cell = test["cell"] if test else Cell(sample, rock, **cell_options)
            if test and spread:
                cell.sim.attach(comm)
            tag = f"{s3 / 1e6:g}MPa" + (f"_{rate:g}per_s" if args.rate_study else "")
            hist = (
                History(case.path(f"history_{tag}.csv")) if comm.rank == 0 or not spread else None
            )

            def record(r, hist=hist):
                return hist and hist.record(eps_a=r[0], q=r[1], eps_v=r[2], broken=r[3], time=r[4])

            for r in test["rows"] if test else []:  # the rows before the checkpoint
                record(r)

            coord0 = test["coordination0"] if test else cell.coordination()  # at installation

            def offer(state, coord0=coord0, s3=s3, rate=rate):
                state["coordination0"] = coord0
                state["for"] = (s3, rate)
                run["test"] = state
                steps = done_steps() + state["cell"].sim.steps
                # the fixed step became unstable: save, and resume with a smaller one
                if state.get("outgrown"):
                    save(steps)
                    ckpt.close()
                    raise SystemExit(
                        f"triaxial: {state['outgrown']} Checkpoint written to {ckpt.path}; run the "
                        "same command with --resume to continue with the step re-derived for the "
                        "stiffer network."
                    )
                offer_save(steps)

            t0 = time.perf_counter()
            res = triaxial(
                cell, s3, args.strain, rate, callback=record, state=test, checkpoint=offer
            )
            if hist:
                hist.close()
            run["test"] = None
            k = int(np.argmax(res["q"]))
            row = {
                "confinement": s3,
                "rate": rate,
                "inertial_number": cell.inertial_number(rate, s3),
                "q_peak": float(res["q"][k]),
                "eps_a_at_peak": float(res["eps_a"][k]),
                "q_final": float(res["q"][-1]),
                "softening_index": softening_index(res["q"]),
                "roughness": roughness(res["eps_a"], res["q"]),
                "eps_v_final": float(res["eps_v"][-1]),
                "bonds": cell.bonds0,
                "broken": int(res["broken"][-1]),
                "coordination_installed": coord0,
                "coordination_consolidated": res.pop("coordination"),
                "coordination_end": cell.coordination(),
                "steps": cell.sim.steps,
                "dt": cell.sim.dt,
                "wall_s": time.perf_counter() - t0,
                "ledger_relative_error": cell.sim.energy_balance()["relative_error"],
                "timers_s": dict(cell.sim.timers),
            }
            row["rank"] = comm.rank
            row["report"] = (
                f"sigma3 {s3 / 1e6:g} MPa at {rate:g}/s (I {row['inertial_number']:.2e}, rank "
                f"{comm.rank}): q peak {row['q_peak'] / 1e6:.3f} MPa at eps_a "
                f"{row['eps_a_at_peak']:.4f}, "
                f"final {row['q_final'] / 1e6:.3f} MPa (softening index "
                f"{row['softening_index']:.3f}), "
                f"eps_v {row['eps_v_final']:.4f}, broken {row['broken']}/{row['bonds']}, "
                f"{row['steps']} steps in {row['wall_s']:.1f} s\n"
                + cell.sim.timers.report(
                    steps=cell.sim.steps, particles=len(sample.r) if spread else cell.sim.p.n
                )
            )
            study.append({"row": row, "curve": res})
            if comm.size == 1 or spread:
                case.print(row["report"])
            if args.checkpoint_every:  # every finished test is kept
                save(done_steps())
            offer_save(done_steps())
    ckpt.close()
    studies = {s3: run["studies"][s3] for s3 in mine} if comm.rank == 0 or not spread else {}
else:
    studies = {}
# rank 0 gathers every rank's confinements (collective) and puts them in order
parts = case.gather(studies)
if comm.rank == 0:
    studies = {k: v for part in parts for k, v in part.items()}
    if comm.size > 1 and not spread:
        for s3 in confinements:
            for e in studies[s3]:
                case.print(e["row"]["report"])
    for st in studies.values():
        for e in st:
            e["row"].pop("report", None)
            e["row"]["p_at_peak"] = e["row"]["confinement"] + e["row"]["q_peak"] / 3.0
    rows = [studies[s3][-1]["row"] for s3 in confinements]  # each confinement's finest rate
    curves = [studies[s3][-1]["curve"] for s3 in confinements]
    # the confinement where the softening index falls to 0.05 (linear between neighbours)
    idx = np.array([r["softening_index"] for r in rows])
    transition, bracket = None, None
    for a in range(len(rows) - 1):
        if idx[a] > 0.05 >= idx[a + 1]:
            f = (idx[a] - 0.05) / (idx[a] - idx[a + 1])
            transition = confinements[a] + f * (confinements[a + 1] - confinements[a])
            bracket = [confinements[a], confinements[a + 1]]
            break
    rate_study = None
    if args.rate_study:
        keep = (
            "rate",
            "inertial_number",
            "q_peak",
            "softening_index",
            "roughness",
            "eps_a_at_peak",
            "broken",
            "steps",
            "wall_s",
        )
        rate_study = {
            "criterion": "halve the rate until peak q changes by < 3 % and the softening index by "
            "< 0.03",
            "converged": {f"{s3 / 1e6:g}": converged(studies[s3]) for s3 in confinements},
            # the slowest rate any confinement needed (the coarser of its converged pair); null if
            # one did not
            "converged_rate": min(studies[s3][-2]["row"]["rate"] for s3 in confinements)
            if all(converged(studies[s3]) for s3 in confinements)
            else None,
            "runs": {
                f"{s3 / 1e6:g}": [{k: e["row"][k] for k in keep} for e in studies[s3]]
                for s3 in confinements
            },
        }
    write_summary(
        case.path("summary.json"),
        {
            "grains": len(sample.r),
            "porosity": sample.porosity,
            "floating_removed": sample.meta.get("floating_removed", 0),
            "shape": args.shape,
            "walls": walls,
            "scale": args.scale,
            "size_mm": args.size,
            "strain": args.strain,
            "rate": rows[0]["rate"],
            "handover": args.handover,
            "update": args.update,
            "far_field": not args.no_far_field,
            "lock_spins": not args.no_spin_lock,
            "g_b_over_d00": rock.g_b_over_d00,
            "rows": rows,
            "transition_confinement": transition,
            "transition_bracket": bracket,
            "transition_note": "confinement where (q_peak - q_final)/q_peak falls to 0.05 (linear "
            "between the bracket's two confinements); null when not bracketed",
            "envelope": {
                "p_at_peak": [r["p_at_peak"] for r in rows],
                "q_peak": [r["q_peak"] for r in rows],
            },
            "rate_study": rate_study,
        },
    )

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    for s3, c in zip(confinements, curves):
        ax[0].plot(100 * c["eps_a"], c["q"] / 1e6, label=f"{s3 / 1e6:g} MPa")
        ax[1].plot(100 * c["eps_a"], 100 * c["eps_v"], label=f"{s3 / 1e6:g} MPa")
    ax[0].set_ylabel("deviatoric stress q [MPa]")
    ax[1].set_ylabel("volumetric strain [%] (compression +)")
    for a in ax[:2]:
        a.set_xlabel("axial strain [%]")
        a.legend(title="confinement")
    pk = np.array([[r["p_at_peak"], r["q_peak"], r["softening_index"]] for r in rows]) / [
        1e6,
        1e6,
        1,
    ]
    ax[2].plot(pk[:, 0], pk[:, 1], "o-")
    for pp, qq, si in pk:
        ax[2].annotate(
            f"SI {si:.2f}", (pp, qq), textcoords="offset points", xytext=(4, 4), fontsize=8
        )
    ax[2].set_xlabel("mean stress at peak p [MPa]")
    ax[2].set_ylabel("peak q [MPa]")
    ax[2].set_title("strength envelope (SI: softening index)")
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(
        f"triaxial compression, {args.shape} {len(sample.r)} grains, n = {sample.porosity:.3f}, "
        f"S = {args.scale:g}, rates {'/'.join(format(r['rate'], 'g') for r in rows)}/s, "
        f"{args.update}"
    )
    fig.tight_layout()
    fig.savefig(case.path("triaxial.png"), dpi=120)
    if args.rate_study:
        fig, ax = plt.subplots(
            1, len(confinements), figsize=(4 * len(confinements), 3.6), squeeze=False
        )
        for a, s3 in zip(ax[0], confinements):
            for e in studies[s3]:
                a.plot(
                    100 * e["curve"]["eps_a"],
                    e["curve"]["q"] / 1e6,
                    label=f"{e['row']['rate']:g}/s (I {e['row']['inertial_number']:.1e})",
                )
            a.set_title(f"{s3 / 1e6:g} MPa")
            a.set_xlabel("axial strain [%]")
            a.set_ylabel("q [MPa]")
            a.legend(fontsize=7)
            a.grid(alpha=0.3)
        fig.suptitle("rate study: the axial rate halved until peak q and softening index settle")
        fig.tight_layout()
        fig.savefig(case.path("rate_study.png"), dpi=110)
    case.print(
        "softening-hardening transition at "
        + (
            f"{transition / 1e6:.3g} MPa (between {bracket[0] / 1e6:g} and {bracket[1] / 1e6:g})"
            if transition
            else "n/a (not bracketed by the confinements)"
        )
        + "; q_peak "
        + "/".join(f"{r['q_peak'] / 1e6:.2f}" for r in rows)
        + " MPa; softening index "
        + "/".join(f"{r['softening_index']:.2f}" for r in rows)
        + f" at {', '.join(f'{c / 1e6:g}' for c in confinements)} MPa"
    )
case.wait()
