"""Benchmark: the pile's coupled loop against the DEM engine, and what the paper's scene would cost.

The default pile scene (femdem.problems.pile.PileScene) is jacked over its first --travel D of
pile travel (from its start 0.02 D above the surface) four ways, one after the other in one
run: coupled with the FEM far field, coupled with the FDM far field, with the bridging
handshake (FEM; over --bridging-travel D, as it steps the continuum at every DEM step), and
the same DEM zone with its shell held where the coupling would have put
it at rest (dem-alone: no continuum at all). Each prints its phases (femdem.timing) and its
rate in particle-steps per second of jacking. Then:
- the box deck of cases/bench_dem.py (the linear law on 46k grains): the engine's rate on
  this machine in this hour, which the pile's rates are divided by;
- a probe of the paper scene's size: a bonded Maastricht sample of --probe-grains grains at
  S = 1 (a cached cube tiled to that count, bonds installed over the whole), stepped
  --probe-steps steps three times with the pile's step bound and damping; its median rate, with the
  coupled / dem-alone ratio measured above, and the paper scene's step count (5 D of shoulder depth
  at v = 1 m/s, the DEM step 0.7 of the probe's stable one) give the paper scene's wall time on
  this machine.

Writes results/bench_pile/summary.json, bench_pile.csv (a row per run) and bench_pile.png
(bars of microseconds per grain-step by phase). Last line:
`pile particle-steps/s: fem <a> fdm <b> dem-alone <c> box-deck <d> paper-scene estimate <h> h`.

Run:   .venv/bin/python cases/bench_pile.py        (the pile on one rank; about 10 minutes)
"""

import math
import os
import time

import numpy as np
from mpi4py import MPI

from femdem.io.arguments import count, positive
from femdem.io.cache import cache_folder
from femdem.io.case import Case
from femdem.io.history import History, append_benchmark, write_summary
from femdem.problems.pile import SMOKE, PileRun, PileScene
from femdem.timing import PHASES

# the paper scene: S = 1, quarter of 3 D x 8 D, 5 D deep
PAPER = dict(grains=4.3e4, depth=5.0, velocity=1.0)

case = Case("bench_pile", __doc__.splitlines()[0], comm=MPI.COMM_WORLD)
P = case.parser
P.add_argument(
    "--travel",
    type=positive(hi=1.0, hint="the DEM zone is 3.5 D deep"),
    default=0.3,
    help="pile travel jacked in each run, D (default 0.3)",
)
P.add_argument(
    "--bridging-travel",
    type=positive(hi=1.0, hint="the DEM zone is 3.5 D deep"),
    default=0.1,
    help="pile travel of the bridging run, D (default 0.1: it steps the continuum at every DEM "
    "step)",
)
P.add_argument(
    "--probe-grains",
    type=count(100, 2_000_000),
    default=int(PAPER["grains"]),
    help="grains of the paper-scene probe (default 43,000)",
)
P.add_argument(
    "--probe-steps", type=count(1, 100_000), default=300, help="steps the probe is timed over"
)
P.add_argument(
    "--samples", default=cache_folder("samples"), help="folder that caches generated samples"
)
P.add_argument(
    "--smoke", action="store_true", help="the smallest run (the smoke pile, a small probe and deck)"
)
P.add_argument(
    "--log",
    default="docs/results/benchmarks.csv",
    help="the benchmarks' history CSV a full run appends its figures to (default "
    "docs/results/benchmarks.csv, where that folder exists; '' for none)",
)
args = case.parse()
if case.comm.size > 1:
    case.parser.error(
        "bench_pile runs the pile on one rank (mpirun -n 1); the ranks' layouts are cases/pile.py's"
    )
if args.smoke:
    args.travel, args.bridging_travel, args.probe_grains, args.probe_steps = 0.05, 0.03, 1500, 20


def jack(backend, handshake="layer", hold_shell=False, travel=None):
    """One pile run over ``travel`` D (default --travel); its rate and phases (s and us per
    grain-step)."""
    scene = PileScene(**(SMOKE if args.smoke else {}))
    run = PileRun(
        scene,
        backend=backend,
        handshake=handshake,
        comm=MPI.COMM_SELF,
        cache_dir=args.samples,
        log=lambda *a, **k: None,
    )
    if hold_shell:  # the shell stays driven at rest, and nothing steps a far field
        run.cp = run.cont = None
    steps = int(math.ceil((travel or args.travel) * scene.diameter / (scene.velocity * run.sim.dt)))
    before = run.sim.steps
    timers = run.sim.timers  # (on one rank the coupling books into the DEM's timer)
    # first to the record after the ramp (the pile speeds up over its first scene.ramp D of
    # travel), then on: the part past it is what a deep run is made of
    ramp = int(math.ceil(2.0 * scene.ramp * scene.diameter / (scene.velocity * run.sim.dt)))
    run.run(records=200, max_steps=min(ramp, steps))
    t_ramp, at_ramp = run.t_jack, run.sim.steps
    mid = {k: float(timers.get(k, 0.0)) for k in PHASES}
    t_past = 0.0
    if run.sim.steps - before < steps:
        run.run(records=200, max_steps=steps)
        t_past = run.t_jack
    run.t_jack = t_ramp + t_past
    taken = run.sim.steps - before
    grains = run.sim.p.n
    phases = {k: float(timers.get(k, 0.0)) for k in PHASES}
    phases["other"] = max(run.t_jack - sum(phases.values()), 0.0)
    past = {k: phases[k] - mid[k] for k in PHASES}
    past["other"] = max(t_past - sum(past.values()), 0.0)
    past_steps = run.sim.steps - at_ramp
    per = 1e6 / (grains * taken)
    name = "dem-alone" if hold_shell else (backend if handshake == "layer" else "bridging")
    travelled = (run.tip0 - float(run.pile.point[2])) / scene.diameter
    row = {
        "run": name,
        "grains": grains,
        "steps": taken,
        "n_sub": run.cp.n if run.cp else 1,
        # (kg added under the shell, kg those nodes had: the scene's mass_scaling)
        "added_mass_kg": list(run.cp.added_mass) if run.cp and run.cp.added_mass else None,
        "dt_s": run.sim.dt,
        "travel_D": travelled,
        "wall_s_per_D": run.t_jack / travelled,
        "wall_jack_s": run.t_jack,
        "particle_steps_per_s": grains * taken / run.t_jack,
        "us_per_grain_step": run.t_jack * per,
        **{f"{k}_us": v * per for k, v in phases.items()},
        "share": {k: v / run.t_jack for k, v in phases.items()},
        "past_ramp": {
            "steps": past_steps,
            "particle_steps_per_s": grains * past_steps / t_past if t_past > 0 else None,
            "share": {k: v / t_past for k, v in past.items()} if t_past > 0 else None,
        },
    }
    case.print(
        f"{name}: {grains} grains, {taken} steps of {run.sim.dt:.3g} s (n_sub {row['n_sub']}) in "
        f"{run.t_jack:.1f} s, {row['wall_s_per_D']:.0f} s per D of travel: "
        f"{row['particle_steps_per_s']:.3e} particle-steps/s; past the ramp ({past_steps} steps) "
        f"{row['past_ramp']['particle_steps_per_s'] or 0:.3e}, other "
        f"{100 * (row['past_ramp']['share'] or {}).get('other', 0):.1f} %\n"
        + timers.report(wall=run.t_jack, steps=taken, particles=grains)
    )
    return row


def box_deck():
    """The box deck's particle-steps/s (3000 steps to settle, 2000 timed, both cores)."""
    from femdem.reference import liggghts_box as box

    nxy, nz = (6, 5) if args.smoke else (38, 32)
    sim = box.build(nxy, nz)
    sim.run(300 if args.smoke else 3000)
    t0 = time.perf_counter()
    timed = 200 if args.smoke else 2000
    sim.run(timed)
    return sim.p.n * timed / (time.perf_counter() - t0), sim.p.n


def probe():
    """A bonded S = 1 rock of about --probe-grains grains (a cached cube tiled), stepped at rest
    with the pile's law and damping: (particle-steps/s, grains, the pile's DEM step, s)."""
    from femdem.dem import BondDamageLaw, Simulation
    from femdem.dem.sample import Sample
    from femdem.dem.softrock import SoftRock
    from femdem.problems.element_tests import rock_sample

    rock = SoftRock()
    edge = 1.0e-3 if args.smoke else 1.5e-3
    cube = rock_sample(rock, [edge] * 3, porosity=0.52, cache_dir=args.samples)
    k = max(1, int(math.ceil(args.probe_grains / cube.r.size)))
    # tiles along z first, then x and y, as a tall zone grows
    nx = ny = max(1, int(round((k / 4) ** 0.5))) if k >= 4 else 1
    nz = int(math.ceil(k / (nx * ny)))
    shifts = [np.array([i, j, m]) * edge for i in range(nx) for j in range(ny) for m in range(nz)]
    x = np.concatenate([cube.x + s for s in shifts])
    r = np.tile(cube.r, len(shifts))
    s = Sample(x, r, np.zeros(3), np.array([nx, ny, nz]) * edge, cube.porosity)
    s.install_bonds(rock.g_b)
    sim = Simulation(
        s.particles(rock.density),
        BondDamageLaw(rock),
        local_damping=PileScene.local_damping,
        step_bound=PileScene.step_bound,
    )
    sim.install_bonds(s.bonds)
    sim.set_dt(PileScene.safety * sim.dt_stable)
    sim.run(20)
    rates = []
    # the median of three: one run of a few hundred steps moved by 30 % with the machine
    for _ in range(3):
        t0 = time.perf_counter()
        sim.run(args.probe_steps)
        rates.append(sim.p.n * args.probe_steps / (time.perf_counter() - t0))
    return float(np.median(rates)), sim.p.n, sim.dt


def warm(backend, hold_shell=False):
    """The compiled kernels the jacking calls first (the coupled loop and the far field's step,
    or the DEM's ramp loop: the rock's build steps the DEM alone), loaded in a smoke pile of
    the same law and threads, so that no run's jacking pays for a first call's load from the
    cache (or its compile)."""
    run = PileRun(
        PileScene(**SMOKE),
        backend=backend,
        comm=MPI.COMM_SELF,
        cache_dir=args.samples,
        log=lambda *a, **k: None,
    )
    if hold_shell:
        run.cp = run.cont = None
    run.run(records=200, max_steps=300)


for backend in ("fem", "fdm"):
    warm(backend)
warm("fem", hold_shell=True)
t0 = time.perf_counter()
rows = [
    jack("fem"),
    jack("fdm"),
    jack("fem", handshake="bridging", travel=args.bridging_travel),
    jack("fem", hold_shell=True),
]
deck_rate, deck_grains = box_deck()
case.print(f"box deck: {deck_grains} grains, {deck_rate:.3e} particle-steps/s")
probe_rate, probe_grains, probe_dt = probe()
by = {r["run"]: r for r in rows}
coupled_over_alone = by["fem"]["particle_steps_per_s"] / by["dem-alone"]["particle_steps_per_s"]
# (a deep run is almost all past the ramp: the paper scene's coupled cost comes from the two
# rates past it)
past = [by[k]["past_ramp"]["particle_steps_per_s"] for k in ("fem", "dem-alone")]
past_over_alone = past[0] / past[1] if all(past) else coupled_over_alone
D = PileScene.diameter
travel = (0.02 + 0.5 / math.tan(math.radians(0.5 * PileScene.apex_angle)) + PAPER["depth"]) * D
paper_steps = travel / (PAPER["velocity"] * probe_dt)
paper_h = PAPER["grains"] * paper_steps / (probe_rate * past_over_alone) / 3600.0
paper_h_whole = PAPER["grains"] * paper_steps / (probe_rate * coupled_over_alone) / 3600.0
case.print(
    f"probe: {probe_grains} bonded grains at S = 1, {probe_rate:.3e} particle-steps/s, DEM step "
    f"{probe_dt:.3g} s: the paper scene is {paper_steps:.3g} steps of {PAPER['grains']:.3g} grains"
)

summary = {
    "runs": rows,
    "box_deck_particle_steps_per_s": deck_rate,
    "box_deck_grains": deck_grains,
    "ratio_to_box_deck": {r["run"]: r["particle_steps_per_s"] / deck_rate for r in rows},
    "ratio_to_box_deck_past_ramp": {
        r["run"]: (r["past_ramp"]["particle_steps_per_s"] or 0.0) / deck_rate for r in rows
    },
    "coupled_over_alone": {"whole": coupled_over_alone, "past_ramp": past_over_alone},
    "coupled_over_dem_alone": {
        r["run"]: r["particle_steps_per_s"] / by["dem-alone"]["particle_steps_per_s"] for r in rows
    },
    "probe": {
        "grains": probe_grains,
        "steps": args.probe_steps,
        "particle_steps_per_s": probe_rate,
        "dt_s": probe_dt,
        "bonded_over_box_deck": probe_rate / deck_rate,
    },
    "paper_scene": {
        "grains": PAPER["grains"],
        "steps": paper_steps,
        "hours": paper_h,
        "hours_from_whole_runs": paper_h_whole,
        "hours_at_box_deck_2.1e7": paper_h * deck_rate / 2.1e7,
    },
    "travel_D": args.travel,
    "smoke": args.smoke,
    "wall_s": time.perf_counter() - t0,
}
if case.rank == 0:
    write_summary(case.path("summary.json"), summary)
    if args.log and not args.smoke and os.path.isdir(os.path.dirname(os.path.abspath(args.log))):
        append_benchmark(
            args.log,
            "bench_pile",
            {
                **{
                    f"{r['run']}_particle_steps_per_s": (r["particle_steps_per_s"], "1/s")
                    for r in rows
                },
                **{f"{r['run']}_other_share": (r["share"]["other"], "1") for r in rows},
                "fem_over_box_deck": (summary["ratio_to_box_deck"]["fem"], "1"),
                "paper_scene_hours": (paper_h, "h"),
                "paper_scene_hours_at_2.1e7": (paper_h * deck_rate / 2.1e7, "h"),
            },
            box_deck=deck_rate,
        )
    hist = History(case.path("bench_pile.csv"))
    for r in rows:
        hist.record(**{k: v for k, v in r.items() if isinstance(v, (int, float))})
    hist.close()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    bottom = np.zeros(len(rows))
    for k in PHASES + ("other",):
        h = np.array([r[f"{k}_us"] for r in rows])
        if h.any():
            ax.bar([r["run"] for r in rows], h, bottom=bottom, label=k)
            bottom += h
    ax.axhline(1e6 / deck_rate, color="k", ls="--", lw=1, label="box deck (linear law)")
    ax.set_ylabel("wall time per grain-step, us")
    ax.set_title(f"pile, first {args.travel:g} D of travel, one rank")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(case.path("bench_pile.png"), dpi=120)
    plt.close(fig)
for r in rows:
    case.print(
        f"{r['run']}: {r['wall_s_per_D']:.0f} s per D, ratio to the box deck "
        f"{r['particle_steps_per_s'] / deck_rate:.3f}, "
        "over dem-alone "
        f"{r['particle_steps_per_s'] / by['dem-alone']['particle_steps_per_s']:.2f}, "
        f"other {100 * r['share']['other']:.1f} %, coupling (multipliers, exchange, continuum) "
        f"{100 * sum(r['share'][k] for k in ('multipliers', 'exchange', 'continuum')):.1f} %"
    )
case.print(
    f"pile particle-steps/s: fem {by['fem']['particle_steps_per_s']:.3e} fdm "
    f"{by['fdm']['particle_steps_per_s']:.3e} dem-alone "
    f"{by['dem-alone']['particle_steps_per_s']:.3e} "
    f"box-deck {deck_rate:.3e} paper-scene estimate {paper_h:.2f} h"
)
