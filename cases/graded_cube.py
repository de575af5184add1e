"""The graded zone's check: a prism graded across its middle against uniform prisms of both S.

A graded DEM zone (particle refinement, docs/softrock.md "Graded samples") is only worth its
saving if the rock it makes is the same rock. This case builds, on each seed, three prisms
of the same size: uniform at S_min, uniform at S_max, and graded across its middle (S_min for
x below the mid-plane, S_max beyond a transition of --ramp coarse grains, the pairs of mixed
grains by the mixing rule). Each is consolidated to --confinement and held at rest, then
 - a small-strain test along z (axial strain 2e-4, the lateral walls under servo) gives E and nu,
 - a triaxial test at --confinement to --strain gives the peak deviatoric stress q;
and the bonds that broke are counted by where they were: the ratio of the broken bonds' share
in the transition band to the bonds' share there (1: failure does not follow the grading; a
weak plane would show as a ratio well above the uniform prisms' own values at the same band).
The graded prism passes where its mean E, nu and q lie within the uniform prisms' range (the
lower mean less its seed SD to the higher mean plus its seed SD).
Writes <out>/: summary.json, history.csv (every run's q-eps_a rows), graded_cube.png (the
curves, the three figures by kind with their seed scatter, and a slice of the graded prism's
broken bonds across the band). Runs already done are kept in <out>/runs/ and not redone.
Under mpirun -n k the runs are shared over the ranks.
Run:   .venv/bin/python cases/graded_cube.py [--grade 1:2] [--seeds 0,1,2]
"""

import json
import os
import time

import numpy as np
from mpi4py import MPI

from femdem.dem.grading import PlanarGrade
from femdem.dem.softrock import SoftRock
from femdem.io.arguments import count, grade_spec, number
from femdem.io.atomic import write_atomically
from femdem.io.cache import cache_folder
from femdem.io.case import Case
from femdem.io.history import write_summary
from femdem.problems.calibration import settle_at_rest, small_strain_test
from femdem.problems.element_tests import TriaxialCell, check_sample_size, rock_sample, triaxial

KINDS = ("fine", "coarse", "graded")
POROSITY = 0.52  # the calibrated rock's
SMALL_STRAIN = 2e-4


def seeds_list(text):
    try:
        out = [int(s) for s in str(text).split(",")]
    except ValueError:
        raise ValueError(f"--seeds: expected whole numbers and commas, got {text!r}") from None
    if not out or min(out) < 0 or len(set(out)) != len(out):
        raise ValueError(f"--seeds: expected distinct whole numbers >= 0, got {text!r}")
    return out


case = Case(
    "graded_cube",
    __doc__.splitlines()[0],
    smoke={"grade": "4:8", "edge": 3.5, "ramp": 1.0, "seeds": "0", "strain": 0.012, "rate": 400.0},
    comm=MPI.COMM_WORLD,
)
P = case.parser
P.add_argument(
    "--grade",
    type=grade_spec(number(float, lo=0.25, hi=20.0)),
    default="1:2",
    metavar="S_MIN:S_MAX",
    help="the two grain scales (default 1:2, the paper scene's graded zone)",
)
P.add_argument(
    "--edge",
    type=number(float, lo=3.0, hi=30.0),
    default=7.0,
    help="the prism's side in coarse d50 (S_max); it is twice as tall (default 7, as the pile's "
    "strength tests)",
)
P.add_argument(
    "--ramp",
    type=number(float, lo=0.0, hi=10.0),
    default=2.0,
    help="width of the transition, coarse d50 (default 2, the pile's; 0: a step)",
)
P.add_argument("--seeds", type=str, default="0,1,2", help="samples, e.g. 0,1,2")
P.add_argument(
    "--confinement",
    type=number(float, lo=1e4, hi=20e6),
    default=0.5e6,
    help="confining stress of both tests, Pa (default 0.5e6)",
)
P.add_argument(
    "--strain",
    type=number(float, lo=1e-3, hi=0.2),
    default=0.025,
    help="triaxial axial strain (default 0.025: the peak at 0.5 MPa comes near 0.011)",
)
P.add_argument(
    "--rate",
    type=number(float, lo=1.0, hi=5000.0),
    default=200.0,
    help="triaxial axial strain rate, 1/s (default 200, the pile calibration's)",
)
P.add_argument("--records", type=count(10, 10_000), default=80, help="rows per triaxial curve")
P.add_argument(
    "--samples", default=cache_folder("samples"), help="folder that caches generated samples"
)
args = case.parse()
try:
    seeds = seeds_list(args.seeds)
except ValueError as e:
    P.error(str(e))
s_min, s_max, _ = args.grade  # (argparse reads a string default through its type too)
if s_max == s_min:
    P.error("--grade: S_MAX must be larger than S_MIN for a graded prism (e.g. 1:2)")
fine_rock, coarse_rock = SoftRock().upscaled(s_min), SoftRock().upscaled(s_max)
pct, d = coarse_rock.sizes()
d50c = float(np.interp(50.0, pct, d))
size = np.array([args.edge, args.edge, 2.0 * args.edge]) * d50c
ramp = args.ramp * d50c
grade = PlanarGrade(s_max / s_min, start=0.5 * size[0] - 0.5 * ramp, ramp=ramp)
try:  # the largest sample (uniform fine) must fit before anything runs
    n_fine = check_sample_size(
        fine_rock, float(np.prod(size)), POROSITY, "graded_cube", "a smaller --edge"
    )
except Exception as e:
    P.error(str(e))
runs_dir = case.path("runs")
tag = {
    "grade": [s_min, s_max],
    "edge": args.edge,
    "ramp": args.ramp,
    "confinement": args.confinement,
    "strain": args.strain,
    "rate": args.rate,
    "porosity": POROSITY,
    "records": args.records,
}


def band_ratio(sample, events):
    """(broken bonds' share in the transition band) / (bonds' share there), None without
    broken bonds: the band is the ramp widened by half a coarse d50 each side."""
    mid, half = 0.5 * size[0], 0.5 * (ramp + d50c)
    b = sample.bonds
    xb = 0.5 * (sample.x[b[:, 0], 0] + sample.x[b[:, 1], 0])
    share_bonds = float(np.mean(np.abs(xb - mid) < half))
    if len(events["x"]) == 0 or share_bonds == 0:
        return None, share_bonds
    share_broken = float(np.mean(np.abs(events["x"][:, 0] - mid) < half))
    return share_broken / share_bonds, share_bonds


def one_run(kind, seed):
    """E, nu, the triaxial curve and the broken bonds of one prism (kind, seed)."""
    rock = coarse_rock if kind == "coarse" else fine_rock
    t0 = time.perf_counter()
    sample = rock_sample(
        rock,
        size,
        porosity=POROSITY,
        seed=seed,
        cache_dir=args.samples,
        grade=grade if kind == "graded" else None,
    )
    t_sample = time.perf_counter() - t0
    cell = TriaxialCell(sample, rock, local_damping=0.7)
    cell.consolidate(args.confinement)
    settle_at_rest(cell, args.confinement, tol=2.5e-4 * SMALL_STRAIN)
    E, nu = small_strain_test(cell, 2, args.confinement, SMALL_STRAIN)
    cell = TriaxialCell(sample, rock, local_damping=0.7)
    every = max(50, int(args.strain / args.rate / cell.sim.dt / args.records))
    res = triaxial(cell, args.confinement, args.strain, args.rate, record_every=every)
    events = cell.sim.broken_bonds()
    ratio, share = band_ratio(sample, events)
    k = int(np.argmax(res["q"]))
    return {
        "kind": kind,
        "seed": seed,
        "grains": int(sample.r.size),
        "bonds": int(len(sample.bonds)),
        "porosity": float(sample.porosity),
        "E_Pa": E,
        "nu": nu,
        "q_peak_Pa": float(res["q"][k]),
        "eps_a_peak": float(res["eps_a"][k]),
        "broken_bonds": int(res["broken"][-1]),
        "band_ratio": ratio,
        "band_bond_share": share,
        "curve": {"eps_a": res["eps_a"].tolist(), "q": res["q"].tolist()},
        "broken_x": events["x"][:, [0, 2]].tolist() if kind == "graded" else [],
        "wall_s": time.perf_counter() - t0,
        "sample_s": t_sample,
    }


def run_path(kind, seed):
    import hashlib

    key = hashlib.sha1(json.dumps({**tag, "kind": kind}, sort_keys=True).encode()).hexdigest()
    return os.path.join(runs_dir, f"{kind}_s{seed}_{key[:10]}.json")


todo = [(k, s) for s in seeds for k in KINDS]
mine = todo[case.rank :: case.comm.size]
case.print(
    f"graded_cube: S {s_min:g} -> {s_max:g}, prism {size[0] * 1e3:.3g} x {size[1] * 1e3:.3g} x "
    f"{size[2] * 1e3:.3g} mm (about {n_fine:.0f} grains uniform fine), transition "
    f"{args.ramp:g} coarse d50, seeds {seeds}"
)
done = {}
for kind, seed in mine:
    path = run_path(kind, seed)
    if os.path.exists(path):
        with open(path) as fh:
            done[(kind, seed)] = json.load(fh)
        continue
    out = one_run(kind, seed)
    os.makedirs(runs_dir, exist_ok=True)
    write_atomically(path, lambda fh, out=out: json.dump(out, fh), binary=False)
    done[(kind, seed)] = out
    if not args.quiet:
        print(
            f"  {kind:6s} seed {seed}: {out['grains']} grains, E {out['E_Pa'] / 1e6:.1f} MPa, "
            f"nu {out['nu']:.3f}, q_peak {out['q_peak_Pa'] / 1e6:.3f} MPa, band ratio "
            f"{out['band_ratio'] or 0:.2f} ({out['wall_s']:.0f} s)",
            flush=True,
        )
parts = case.gather(done)
if case.rank == 0:
    runs = {k: v for part in parts for k, v in part.items()}
    figures = ("E_Pa", "nu", "q_peak_Pa", "band_ratio")
    stats = {}
    for kind in KINDS:
        rows = [runs[(kind, s)] for s in seeds]
        stats[kind] = {}
        for f in figures:
            v = [r[f] for r in rows if r[f] is not None]  # (no band ratio without breakage)
            stats[kind][f] = {
                "mean": float(np.mean(v)) if v else None,
                "sd": float(np.std(v, ddof=1)) if len(v) > 1 else 0.0,
                "values": v,
            }
        stats[kind]["grains"] = float(np.mean([r["grains"] for r in rows]))
        stats[kind]["wall_s"] = float(np.mean([r["wall_s"] for r in rows]))
    verdict = {}
    for f in ("E_Pa", "nu", "q_peak_Pa"):
        a, b = stats["fine"][f], stats["coarse"][f]
        lo = min(a["mean"] - a["sd"], b["mean"] - b["sd"])
        hi = max(a["mean"] + a["sd"], b["mean"] + b["sd"])
        g = stats["graded"][f]["mean"]
        verdict[f] = {"graded": g, "uniform_range": [lo, hi], "within": bool(lo <= g <= hi)}
    uniform_band = [
        r["band_ratio"]
        for r in runs.values()
        if r["kind"] != "graded" and r["band_ratio"] is not None
    ]
    graded_band = stats["graded"]["band_ratio"]["mean"]
    top = max(uniform_band) if uniform_band else None
    verdict["band_ratio"] = {
        "graded": graded_band,
        "uniform_max": top,
        "within": bool(graded_band is not None and top is not None and graded_band <= top),
    }
    with open(case.path("history.csv"), "w") as fh:
        fh.write("kind,seed,eps_a,q_Pa\n")
        for (kind, seed), r in sorted(runs.items(), key=lambda kv: (kv[0][1], kv[0][0])):
            for e, q in zip(r["curve"]["eps_a"], r["curve"]["q"]):
                fh.write(f"{kind},{seed},{e:.6g},{q:.6g}\n")
    write_summary(
        case.path("summary.json"),
        {
            "grade": {"S_min": s_min, "S_max": s_max, "ramp_d50_coarse": args.ramp},
            "prism_m": size.tolist(),
            "confinement_Pa": args.confinement,
            "strain": args.strain,
            "rate_per_s": args.rate,
            "seeds": seeds,
            "stats": stats,
            "verdict": verdict,
            "runs": [
                {k: v for k, v in r.items() if k not in ("curve", "broken_x")}
                for r in runs.values()
            ],
        },
    )

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {"fine": "tab:blue", "coarse": "tab:orange", "graded": "tab:green"}
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.6))
    for (kind, seed), r in sorted(runs.items()):
        ax[0].plot(
            np.array(r["curve"]["eps_a"]) * 100,
            np.array(r["curve"]["q"]) / 1e6,
            color=colours[kind],
            lw=1,
            label=f"{kind}" if seed == seeds[0] else None,
        )
    ax[0].set(xlabel="axial strain (%)", ylabel="q (MPa)", title="triaxial curves")
    ax[0].legend()
    names = {"E_Pa": ("E (MPa)", 1e6), "nu": ("nu", 1.0), "q_peak_Pa": ("q peak (MPa)", 1e6)}
    for n, (f, (_, unit)) in enumerate(names.items()):
        for k, kind in enumerate(KINDS):
            v = np.array(stats[kind][f]["values"]) / unit
            m = stats[kind][f]["mean"] / unit
            x = n + (k - 1) * 0.22
            ref = stats["fine"][f]["mean"] / unit
            ax[1].plot([x] * len(v), v / ref, "o", color=colours[kind], alpha=0.5)
            ax[1].plot(x, m / ref, "_", color=colours[kind], ms=20)
    ax[1].axhline(1.0, color="0.7", lw=0.8)
    ax[1].set_xticks(range(3), [v[0] for v in names.values()])
    ax[1].set(ylabel="over the uniform fine prisms' mean", title="by kind, each seed a dot")
    g0 = next((r for (kind, s), r in sorted(runs.items()) if kind == "graded"), None)
    if g0 is not None and g0["broken_x"]:
        bx = np.array(g0["broken_x"])
        band = np.array([0.5 * size[0] - 0.5 * ramp, 0.5 * size[0] + 0.5 * ramp]) * 1e3
        ax[2].axvspan(*band, color="0.9", label="transition")
        ax[2].plot(bx[:, 0] * 1e3, bx[:, 1] * 1e3, ".", ms=3, color="tab:red", label="broken bond")
        ax[2].set(xlim=(0, size[0] * 1e3), ylim=(0, size[2] * 1e3), aspect="equal")
        ax[2].legend(loc="upper right", fontsize=8)
    ax[2].set(xlabel="x (mm): fine | coarse", ylabel="z (mm)", title="graded prism: broken bonds")
    fig.suptitle(
        f"graded prism S {s_min:g} -> {s_max:g} against uniform prisms, {len(seeds)} seed(s), "
        f"confinement {args.confinement / 1e6:g} MPa"
    )
    fig.tight_layout()
    fig.savefig(case.path("graded_cube.png"), dpi=110)
    for f, (label, unit) in names.items():
        v = verdict[f]
        case.print(
            f"{label:14s} fine {stats['fine'][f]['mean'] / unit:.4g} +- "
            f"{stats['fine'][f]['sd'] / unit:.2g}, coarse {stats['coarse'][f]['mean'] / unit:.4g} "
            f"+- {stats['coarse'][f]['sd'] / unit:.2g}, graded {v['graded'] / unit:.4g}: "
            f"{'within' if v['within'] else 'OUTSIDE'} the uniform range"
        )
    b = verdict["band_ratio"]
    show = lambda v: "none broke" if v is None else f"{v:.2f}"  # noqa: E731
    case.print(
        f"broken bonds in the transition band over their bond share: graded "
        f"{show(b['graded'])}, uniform prisms up to {show(b['uniform_max'])}"
    )
case.wait()
