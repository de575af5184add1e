"""Isotropic compression of bonded Maastricht calcarenite with and without far-field interaction.

The paper's Fig. 1: a bonded sample (porosity 0.52, the calibration of docs/theory.md) is
consolidated by servo-controlled walls to --p0, then compressed at a constant volumetric
strain rate; without the far field the bonds break and the sample loses stress, with it the
response stays ductile. Also times a bonded step against a linear-contact step on the same
sample. Writes results/isotropic/: history_far.csv, history_nofar.csv, isotropic.png,
summary.json. Run:  .venv/bin/mpirun -n 1 .venv/bin/python cases/isotropic.py [--size 1.2 --scale 1]
Under mpirun -n 2 the two runs go to two ranks (each its own DEM) after rank 0 has timed the
steps alone; rank 0 gathers them and writes the summary and figure. With --spread-dem each
run's DEM is spread over all the ranks instead, the runs one after the other (for samples too
big for one core; slabs must stay thicker than the ghost width, about 2.5 d00).
"""

import statistics
import time

import numpy as np
from mpi4py import MPI

from femdem.dem import LinearLaw, Particles, Plane, Simulation
from femdem.io.arguments import count, number, positive
from femdem.io.case import Case
from femdem.io.history import History, write_summary
from femdem.problems.element_tests import (
    TriaxialCell,
    add_rock_options,
    check_cylinder,
    check_sample_size,
    isotropic,
    rock_from,
    rock_sample,
    run_hours,
)

case = Case(
    "isotropic",
    __doc__.splitlines()[0],
    smoke={"size": 0.5, "strain": 0.05, "rate": 800.0, "timing_steps": 20},
    comm=MPI.COMM_WORLD,
)
case.parser.add_argument(
    "--size", type=positive(hi=100.0), default=1.2, help="cube edge in the paper's units (mm)"
)
case.parser.add_argument(
    "--p0",
    type=number(
        float,
        lo=1e3,
        hi=50e6,
        hint="under 1 kPa the servo walls cannot hold a "
        "loose sample; the rock crushes at some 7 MPa isotropic",
    ),
    default=100e3,
    help="consolidation pressure, Pa",
)
case.parser.add_argument(
    "--strain",
    type=number(float, lo=0.0, hi=0.5, lo_open=True),
    default=0.05,
    help="final volumetric strain",
)
case.parser.add_argument(
    "--rate",
    type=number(float, lo=0.1, hi=1e4, hint="slower takes days; faster is not quasi-static"),
    default=400.0,
    help="volumetric strain rate, 1/s",
)
add_rock_options(case.parser)
case.parser.add_argument(
    "--timing-steps",
    type=count(0, 1_000_000),
    default=1000,
    help="steps per timing repeat (3 repeats; 0: no timing)",
)
case.parser.add_argument(
    "--spread-dem",
    action="store_true",
    help="each run's DEM over all the ranks, the runs in turn (default: a run per rank)",
)
args = case.parse()


def step_rate(sim, steps, repeats=3):
    """Median wall time per step (s) and interacting-pair updates per second over ``repeats``."""
    sim.run(50)
    per, upd = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sim.run(steps)
        el = time.perf_counter() - t0
        per.append(el / steps)
        upd.append(sim.contact_count() * steps / el)
    return statistics.median(per), statistics.median(upd)


comm = case.comm
rock, law_options = rock_from(args)
L = args.size * 1e-3
check_cylinder(rock, L, "isotropic: --size", "a cube", grains=3)  # (the smoke cube: 4.3 grains)
grains = check_sample_size(
    rock, L**3, args.porosity, "isotropic", "a larger --scale or a smaller --size"
)
hours = run_hours(
    rock, grains, args.strain, [args.rate], 2 if comm.size == 1 or args.spread_dem else 1
)
if hours > 1.0:  # said before it starts (then runs)
    case.print(
        f"isotropic: this run is estimated at up to {hours:.1f} h ({grains:.3g} grains, two tests "
        "to "
        f"{args.strain:g} at {args.rate:g}/s, at one thread's rate); to shorten it: a smaller "
        "--size, a larger --scale or a faster --rate."
    )
if comm.rank == 0:  # generated once (and cached) before the other ranks read it
    sample = rock_sample(rock, [L, L, L], args.porosity, args.seed, args.samples)
    case.print(
        f"sample: {len(sample.r)} grains, porosity {sample.porosity:.4f}, {len(sample.bonds)} bonds"
    )
case.wait()
if comm.rank != 0:
    sample = rock_sample(rock, [L, L, L], args.porosity, args.seed, args.samples)
timing = None
if comm.rank == 0 and args.timing_steps > 0:
    # speed: the consolidated sample with its bonds intact, the bonded law against the linear
    # contact law on the same grains, walls and pairs: the linear law's far-field gap is set
    # to the bonded law's reach so that it works on every pair the bonded law works on, and
    # its modulus is scaled down by 1e6 so that the grains stay put (the cost of a pair
    # update does not depend on the stiffness)
    cell = TriaxialCell(sample, rock)
    cell.consolidate(args.p0)
    sim = cell.sim
    bonded_step, bonded_upd = step_rate(sim, args.timing_steps)
    walls = [Plane(w.point, w.normal, material=w.material, name=w.name) for w in cell.walls]
    lin = Simulation(
        Particles(sim.p.x, sim.p.r, density=rock.density),
        LinearLaw(
            E_mod=1e-6 * rock.E_mod, kappa=rock.kappa, mu=rock.mu, g_a=cell.law.interaction_range
        ),
        walls,
        local_damping=0.7,
        dt=sim.dt,
        initial_wall_overlap=1.0,
    )
    lin_step, lin_upd = step_rate(lin, args.timing_steps)
    timing = {
        "bonded_step_s": bonded_step,
        "linear_step_s": lin_step,
        "ratio": bonded_step / lin_step,
        "bonded_pair_updates_per_s": bonded_upd,
        "linear_pair_updates_per_s": lin_upd,
        "listed_pairs_bonded": int(sim.nbr.size),
        "listed_pairs_linear": int(lin.nbr.size),
        "interacting_pairs_bonded": sim.contact_count(),
        "interacting_pairs_linear": lin.contact_count(),
        "intact_bonds": sim.intact_bonds(),
        "grains": int(sim.p.n),
    }
case.wait()  # (the other ranks wait: the timing has the machine to itself)
runs = {}
spread = args.spread_dem and comm.size > 1
writes = comm.rank == 0 or not spread  # (a spread run's rows and report come from rank 0)
for far in (True, False) if spread else (True, False)[comm.rank :: comm.size]:
    tag = "far" if far else "nofar"
    cell = TriaxialCell(sample, rock, far_field=far, comm=comm if spread else None, **law_options)
    hist = History(case.path(f"history_{tag}.csv")) if writes else None
    t0 = time.perf_counter()
    res = isotropic(
        cell,
        args.p0,
        args.strain,
        args.rate / 3.0,
        callback=lambda r, hist=hist: (
            hist and hist.record(eps_v=r[0], p=r[1], broken=r[2], time=r[3])
        ),
    )
    if hist:
        hist.close()
    bal = cell.sim.energy_balance()
    p = res["p"]
    k = int(np.argmax(p))
    loss = float((p[k] - p[k:].min()) / p[k])
    modes = cell.sim.broken_bonds()["mode"]
    runs[tag] = {
        "p_peak": float(p[k]),
        "eps_v_at_peak": float(res["eps_v"][k]),
        "p_final": float(p[-1]),
        "stress_loss_after_peak": loss,
        "bonds": cell.bonds0,
        "broken": int(res["broken"][-1]),
        "broken_by_mode": {
            m: int(np.sum(modes == m)) for m in ("tension", "compression", "shear", "bending")
        },
        "steps": cell.sim.steps,
        "wall_s": time.perf_counter() - t0,
        "ledger_relative_error": bal["relative_error"],
        "return_fallbacks": cell.sim.unconverged_returns,
        "timers_s": dict(cell.sim.timers),
    }
    runs[tag]["curve"] = res
    runs[tag]["report"] = (
        f"{tag:>5}: peak p {p[k] / 1e6:.3f} MPa at eps_v {res['eps_v'][k]:.4f}, final "
        f"{p[-1] / 1e6:.3f} MPa, "
        f"loss after peak {100 * loss:.1f} %, broken {runs[tag]['broken']}/{cell.bonds0} bonds, "
        f"{cell.sim.steps} steps in {runs[tag]['wall_s']:.1f} s, ledger "
        f"{bal['relative_error']:.2e} "
        f"({f'{comm.size} ranks' if spread else f'rank {comm.rank}'})\n" + cell.sim.timing_report()
    )
parts = case.gather(runs if writes else {})
if comm.rank == 0:
    runs = {tag: r for part in parts for tag, r in part.items()}
    for tag in ("far", "nofar"):
        case.print(runs[tag].pop("report"))
    write_summary(
        case.path("summary.json"),
        {
            "grains": len(sample.r),
            "dem_ranks": comm.size if spread else 1,
            "porosity": sample.porosity,
            "scale": args.scale,
            "size_mm": args.size,
            "p0": args.p0,
            "rate": args.rate,
            "handover": args.handover,
            "update": args.update,
            "lock_spins": law_options["lock_spins"],
            "g_b_over_d00": rock.g_b_over_d00,
            **{k: {q: v for q, v in r.items() if q != "curve"} for k, r in runs.items()},
            "timing": timing,
        },
    )

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for tag, label in (("far", "with far field"), ("nofar", "without far field")):
        c = runs[tag]["curve"]
        ax[0].plot(100 * c["eps_v"], c["p"] / 1e6, label=label)
        ax[1].plot(100 * c["eps_v"], c["broken"] / runs[tag]["bonds"], label=label)
    ax[0].set_xlabel("volumetric strain [%]")
    ax[0].set_ylabel("mean stress [MPa]")
    ax[1].set_xlabel("volumetric strain [%]")
    ax[1].set_ylabel("broken bonds [fraction]")
    for a in ax:
        a.legend()
        a.grid(alpha=0.3)
    fig.suptitle(
        f"isotropic compression, {len(sample.r)} grains, n = {sample.porosity:.3f}, S = "
        f"{args.scale:g}"
    )
    fig.tight_layout()
    fig.savefig(case.path("isotropic.png"), dpi=120)
    headline = (
        f"far field: peak p {runs['far']['p_peak'] / 1e6:.3f} MPa, loss after peak "
        f"{100 * runs['far']['stress_loss_after_peak']:.1f} %; without: "
        f"{runs['nofar']['p_peak'] / 1e6:.3f} MPa, "
        f"{100 * runs['nofar']['stress_loss_after_peak']:.1f} %"
    )
    if timing:
        headline += (
            f"; bonded step {1e3 * timing['bonded_step_s']:.3f} ms, linear step "
            f"{1e3 * timing['linear_step_s']:.3f} ms, ratio {timing['ratio']:.2f}; pair updates/s "
            "bonded "
            f"{timing['bonded_pair_updates_per_s']:.3g} linear "
            f"{timing['linear_pair_updates_per_s']:.3g}"
        )
    case.print(headline)
case.wait()
