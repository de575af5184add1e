"""Triaxial compression of bonded Maastricht calcarenite at several confinements.

The paper's Fig. 3: a bonded sample (porosity 0.52, the calibration of PHYSICS.md) is
consolidated by servo-controlled walls to each confinement, then shortened at a constant
axial strain rate with the lateral walls under servo control; at low confinement the
deviatoric stress softens after its peak, at high confinement it hardens. The sample is a
1.2 x 1.2 x 2.4 prism in the paper's units (mm) times --size / 1.2. Writes
results/triaxial/: history_<confinement>.csv, triaxial.png, summary.json (peaks, softening
index (peak - final)/peak, the confinement where it falls to 0.05, bond breakage).
Run:  .venv/bin/mpirun -n 1 .venv/bin/python cases/triaxial.py [--confinements 0.2,1,2.5]
Under mpirun -n k the confinements are shared over the ranks (rank r takes the r-th, the
(r+k)-th, ...), each rank with a DEM of its own, and rank 0 gathers them and writes the
summary and figure: each row is the computation one rank alone makes with the same number of
threads (the pair chunks follow the thread count, so other thread counts differ in roundoff,
which a sample's failure amplifies).
With --checkpoint-every N each rank's runs are saved to <out>/checkpoint.pkl (rank 0) or
checkpoint_rank<r>.pkl every N steps (and on SIGTERM or Ctrl-C, which then stop it); the same
command with --resume continues it bit for bit.
"""

import time

import numpy as np

from femdem.problems.element_tests import TriaxialCell, rock_sample, softening_index, triaxial
from femdem.dem.softrock import SoftRock
from femdem.errors import InputError
from femdem.io.case import Case
from femdem.io.history import History, write_summary
from mpi4py import MPI

case = Case("triaxial", __doc__.splitlines()[0],
            smoke={"size": 0.4, "strain": 0.02, "rate": 800.0, "confinements": "0.2,2.5"}, comm=MPI.COMM_WORLD)
case.parser.add_argument("--size", type=float, default=1.2, help="prism width in the paper's units (mm); height 2x")
case.parser.add_argument("--scale", type=float, default=1.0, help="particle upscaling factor S")
case.parser.add_argument("--porosity", type=float, default=0.52)
case.parser.add_argument("--confinements", default="0.2,1,2.5", help="confining stresses, MPa, comma-separated")
case.parser.add_argument("--strain", type=float, default=0.05, help="final axial strain")
case.parser.add_argument("--rate", type=float, default=200.0, help="axial strain rate, 1/s")
case.parser.add_argument("--no-far-field", action="store_true", help="drop the far-field interaction")
case.parser.add_argument("--seed", type=int, default=0)
case.parser.add_argument("--handover", choices=("break", "damage"), default="damage",
                         help="when the unbonded contact joins a bond (femdem/dem/softrock/law.py)")
case.parser.add_argument("--update", choices=("closest-point", "authors"), default="closest-point",
                         help="the bonds' plastic update: closest-point return, or the authors' PFC rule")
case.parser.add_argument("--samples", default="results/samples", help="folder that caches generated samples")
case.add_checkpoint_options()
args = case.parse()
try:
    confinements = sorted(float(c) * 1e6 for c in args.confinements.split(","))
except ValueError:
    raise InputError(f"triaxial: --confinements must be numbers in MPa separated by commas, got '{args.confinements}'.")
if not confinements or min(confinements) <= 0:
    raise InputError("triaxial: --confinements must be positive (MPa).")

comm = case.comm
mine = confinements[comm.rank::comm.size]   # this rank's share
rock = SoftRock().upscaled(args.scale)
L = args.size * 1e-3
if comm.rank == 0:   # generated once (and cached) before the other ranks read it
    sample = rock_sample(rock, [L, L, 2 * L], args.porosity, args.seed, args.samples)
    case.print(f"sample: {len(sample.r)} grains, porosity {sample.porosity:.4f}, {len(sample.bonds)} bonds; "
               f"{len(confinements)} confinements over {comm.size} rank(s)")
comm.Barrier()
if comm.rank != 0:
    sample = rock_sample(rock, [L, L, 2 * L], args.porosity, args.seed, args.samples)
if mine:
    ckpt, saved = case.checkpoints("checkpoint.pkl" if comm.rank == 0 else f"checkpoint_rank{comm.rank}.pkl")
    # the whole run's state: finished confinements, and the test under way
    run = saved or {"args": vars(args), "rows": [], "curves": [], "test": None}
    same = lambda a: {k: v for k, v in a.items() if k not in ("resume", "checkpoint_every", "quiet")}  # noqa: E731
    if saved and same(run["args"]) != same(vars(args)):
        raise InputError("triaxial: --resume with other options than the checkpointed run's; give the same ones.")
    rows, curves = run["rows"], run["curves"]
    for s3 in mine[len(rows):]:
        test = run["test"]
        cell = test["cell"] if test else TriaxialCell(sample, rock, far_field=not args.no_far_field,
                                                      handover=args.handover, update=args.update)
        hist = History(case.path(f"history_{s3 / 1e6:g}MPa.csv"))
        record = lambda r: hist.record(eps_a=r[0], q=r[1], eps_v=r[2], broken=r[3], time=r[4])  # noqa: E731
        for r in test["rows"] if test else []:   # the rows before the checkpoint
            record(r)

        def offer(state):
            run["test"] = state
            steps = sum(r["steps"] for r in rows) + state["cell"].sim.steps
            if state.get("outgrown"):   # the fixed step became unstable: save, and resume with a smaller one
                ckpt.write(run, steps)
                ckpt.close()
                raise SystemExit(f"triaxial: {state['outgrown']} Checkpoint written to {ckpt.path}; run the same "
                                 "command with --resume to continue with the step re-derived for the stiffer network.")
            ckpt.offer(run, steps)

        t0 = time.perf_counter()
        res = triaxial(cell, s3, args.strain, args.rate, callback=record, state=test, checkpoint=offer)
        hist.close()
        run["test"] = None
        k = int(np.argmax(res["q"]))
        row = {"confinement": s3, "q_peak": float(res["q"][k]), "eps_a_at_peak": float(res["eps_a"][k]),
               "q_final": float(res["q"][-1]), "softening_index": softening_index(res["q"]),
               "eps_v_final": float(res["eps_v"][-1]), "bonds": cell.bonds0, "broken": int(res["broken"][-1]),
               "steps": cell.sim.steps, "wall_s": time.perf_counter() - t0,
               "ledger_relative_error": cell.sim.energy_balance()["relative_error"], "timers_s": dict(cell.sim.timers)}
        rows.append(row)
        curves.append(res)
        row["rank"] = comm.rank
        row["report"] = (f"sigma3 {s3 / 1e6:g} MPa (rank {comm.rank}): q peak {row['q_peak'] / 1e6:.3f} MPa at eps_a "
                         f"{row['eps_a_at_peak']:.4f}, final {row['q_final'] / 1e6:.3f} MPa (softening index "
                         f"{row['softening_index']:.3f}), eps_v {row['eps_v_final']:.4f}, broken "
                         f"{row['broken']}/{row['bonds']}, {row['steps']} steps in {row['wall_s']:.1f} s\n"
                         + cell.sim.timers.report(steps=cell.sim.steps, particles=cell.sim.p.n))
        if comm.size == 1:
            case.print(row["report"])
    ckpt.close()
else:
    rows, curves = [], []
# rank 0 gathers every rank's confinements (collective) and puts them in order
parts = comm.gather((rows, curves), root=0)
if comm.rank == 0:
    pairs = sorted(((r, c) for rs, cs in parts for r, c in zip(rs, cs)), key=lambda rc: rc[0]["confinement"])
    rows, curves = [p[0] for p in pairs], [p[1] for p in pairs]
    if comm.size > 1:
        for r in rows:
            case.print(r["report"])
    for r in rows:
        r.pop("report")
    # the confinement where the softening index falls to 0.05 (linear between neighbours)
    idx = np.array([r["softening_index"] for r in rows])
    transition = None
    for a in range(len(rows) - 1):
        if idx[a] > 0.05 >= idx[a + 1]:
            f = (idx[a] - 0.05) / (idx[a] - idx[a + 1])
            transition = confinements[a] + f * (confinements[a + 1] - confinements[a])
            break
    write_summary(case.path("summary.json"), {
        "grains": len(sample.r), "porosity": sample.porosity, "scale": args.scale, "size_mm": args.size,
        "rate": args.rate, "handover": args.handover, "update": args.update, "far_field": not args.no_far_field, "rows": rows,
        "transition_confinement": transition,
        "transition_note": "confinement where (q_peak - q_final)/q_peak falls to 0.05; null when not bracketed"})
    case.print("softening-hardening transition at "
               + (f"{transition / 1e6:.3g} MPa" if transition else "n/a (not bracketed by the confinements)"))

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for s3, c in zip(confinements, curves):
        ax[0].plot(100 * c["eps_a"], c["q"] / 1e6, label=f"{s3 / 1e6:g} MPa")
        ax[1].plot(100 * c["eps_a"], 100 * c["eps_v"], label=f"{s3 / 1e6:g} MPa")
    ax[0].set_ylabel("deviatoric stress q [MPa]")
    ax[1].set_ylabel("volumetric strain [%] (compression +)")
    for a in ax:
        a.set_xlabel("axial strain [%]")
        a.legend(title="confinement")
        a.grid(alpha=0.3)
    fig.suptitle(f"triaxial compression, {len(sample.r)} grains, n = {sample.porosity:.3f}, S = {args.scale:g}")
    fig.tight_layout()
    fig.savefig(case.path("triaxial.png"), dpi=120)
case.comm.Barrier()
