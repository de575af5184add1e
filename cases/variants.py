"""Variants of the soft-rock model against the paper's two claims (Fig. 1 and Fig. 3).

Each variant changes one thing from the baseline (closest-point update, spins locked from
installation, bond gap g_b = 0.4 d00): "authors" (the authors' plastic update), "no-spin-lock"
(grains keep their spins), "g_b-0.13" (bonds installed only within 0.13 d00). For each,
cases/triaxial.py runs the confinements (Fig. 3) and cases/isotropic.py the isotropic
compression with and without far field (Fig. 1), as subprocesses, --jobs at a time on one
thread each; a run whose folder already holds the summary of the same command is reused, so
the comparison can be built up over several sessions. The two claims, as read here:
- Fig. 1: ductile with far field, collapse without: the stress lost after the isotropic peak
  is under 5 % with far field and at least 10 % without.
- Fig. 3: softening at low and hardening at high confinement: the softening index
  (peak - final)/peak is above 0.2 at the lowest confinement and at most 0.02 at the highest.
Writes results/variants/: <variant>/triaxial, <variant>/isotropic (the cases' own output),
comparison.csv, comparison.md (the table for the README), comparison.png, summary.json.
It runs the triaxial.py and isotropic.py that sit beside it.
Run:  .venv/bin/python cases/variants.py [--variants baseline,authors --jobs 2]
"""

import csv
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

from mpi4py import MPI

from femdem.errors import InputError
from femdem.io.arguments import count
from femdem.io.cache import cache_folder
from femdem.io.case import Case
from femdem.io.history import write_summary

HERE = os.path.dirname(os.path.abspath(__file__))
VARIANTS = {
    "baseline": [],
    "authors": ["--update", "authors"],
    "no-spin-lock": ["--no-spin-lock"],
    "g_b-0.13": ["--g-b", "0.13"],
}
DUCTILE, COLLAPSE = 0.05, 0.10  # isotropic stress loss after the peak
SOFTENING, HARDENING = 0.2, 0.02  # softening index at the lowest / highest confinement

case = Case(
    "variants",
    __doc__.splitlines()[0],
    comm=MPI.COMM_WORLD,
    smoke={"variants": "baseline,authors", "smoke_cases": True},
)
case.parser.add_argument(
    "--variants", default=",".join(VARIANTS), help=f"comma-separated, of {list(VARIANTS)}"
)
case.parser.add_argument(
    "--jobs",
    type=count(1, 256),
    default=os.cpu_count() or 1,
    help="runs at a time (one thread each)",
)
case.parser.add_argument(
    "--triaxial",
    default="--no-rate-study",
    help="extra options for cases/triaxial.py (one string; default: its default rate alone)",
)
case.parser.add_argument(
    "--isotropic", default="", help="extra options for cases/isotropic.py (one string)"
)
case.parser.add_argument(
    "--smoke-cases", action="store_true", help="run each case at its own --smoke"
)
case.parser.add_argument(
    "--samples", default=cache_folder("samples"), help="folder that caches generated samples"
)
args = case.parse()
names = [v for v in args.variants.split(",") if v]
bad = [v for v in names if v not in VARIANTS]
if bad or not names:
    raise InputError(
        f"variants: unknown --variants {bad or args.variants!r}; choose among {list(VARIANTS)}."
    )
if case.comm.size > 1:
    raise InputError(
        "variants: run it on one rank (it starts its runs as processes of their own, --jobs at a "
        "time)."
    )


def command(variant, which):
    extra = (args.triaxial if which == "triaxial" else args.isotropic).split()
    if which == "isotropic":
        extra = ["--timing-steps", "0"] + extra
    if args.smoke_cases:
        extra = ["--smoke"] + extra
    return [
        sys.executable,
        os.path.join(HERE, f"{which}.py"),
        "--quiet",
        "--samples",
        args.samples,
        *VARIANTS[variant],
        *extra,
    ]


def run(job):
    """Run one case for one variant, unless its folder holds the summary of the same command."""
    variant, which = job
    out = case.path(os.path.join(variant, which))
    cmd = command(variant, which) + ["--out", out]
    stamp = os.path.join(out, "command.json")
    key = [os.path.basename(c) if c.endswith(".py") else c for c in cmd[1:]]
    if (
        os.path.exists(os.path.join(out, "summary.json"))
        and os.path.exists(stamp)
        and json.load(open(stamp)) == key
    ):
        return job, "reused", ""
    os.makedirs(out, exist_ok=True)
    env = dict(os.environ)
    if args.jobs > 1:  # the runs share the cores: one thread each unless told otherwise
        env.setdefault("NUMBA_NUM_THREADS", "1")
    res = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if res.returncode != 0:
        return job, "failed", res.stderr[-2000:]
    json.dump(key, open(stamp, "w"))
    return job, "ran", res.stdout.strip().splitlines()[-1]


jobs = [(v, w) for v in names for w in ("triaxial", "isotropic")]
with ThreadPoolExecutor(max_workers=args.jobs) as pool:
    for (v, w), how, text in pool.map(run, jobs):
        case.print(f"{v:>13} {w:<9} {how}: {text}")
        if how == "failed":
            raise SystemExit(f"variants: the {w} run of '{v}' failed:\n{text}")

rows = []
for v in names:
    tx = json.load(open(case.path(os.path.join(v, "triaxial", "summary.json"))))
    iso = json.load(open(case.path(os.path.join(v, "isotropic", "summary.json"))))
    r = {
        "variant": v,
        "update": tx["update"],
        "lock_spins": tx["lock_spins"],
        "g_b_over_d00": tx["g_b_over_d00"],
        "grains": tx["grains"],
        "rate": tx["rate"],
        "strain": tx["strain"],
        "confinements_MPa": [t["confinement"] / 1e6 for t in tx["rows"]],
        "q_peak_MPa": [t["q_peak"] / 1e6 for t in tx["rows"]],
        "softening_index": [t["softening_index"] for t in tx["rows"]],
        "broken_fraction": [t["broken"] / t["bonds"] for t in tx["rows"]],
        "transition_MPa": tx["transition_confinement"] / 1e6
        if tx["transition_confinement"]
        else None,
        "iso_peak_far_MPa": iso["far"]["p_peak"] / 1e6,
        "iso_loss_far": iso["far"]["stress_loss_after_peak"],
        "iso_peak_nofar_MPa": iso["nofar"]["p_peak"] / 1e6,
        "iso_loss_nofar": iso["nofar"]["stress_loss_after_peak"],
        "iso_broken_far": iso["far"]["broken"] / iso["far"]["bonds"],
        "iso_broken_nofar": iso["nofar"]["broken"] / iso["nofar"]["bonds"],
    }
    r["fig1_claim"] = bool(r["iso_loss_far"] < DUCTILE and r["iso_loss_nofar"] >= COLLAPSE)
    r["fig3_claim"] = bool(
        r["softening_index"][0] > SOFTENING and r["softening_index"][-1] <= HARDENING
    )
    rows.append(r)

conf = rows[0]["confinements_MPa"]
head = (
    ["variant"]
    + [f"q_peak {c:g} MPa" for c in conf]
    + [f"SI {c:g} MPa" for c in conf]
    + [
        "transition MPa",
        "iso peak far MPa",
        "iso loss far %",
        "iso peak no-far MPa",
        "iso loss no-far %",
        "broken (triaxial, highest)",
        "Fig. 1",
        "Fig. 3",
    ]
)


def cells(r):
    yes = lambda b: "yes" if b else "no"  # noqa: E731
    return (
        [r["variant"]]
        + [f"{q:.2f}" for q in r["q_peak_MPa"]]
        + [f"{s:.3f}" for s in r["softening_index"]]
        + [
            f"{r['transition_MPa']:.2f}" if r["transition_MPa"] else "n/a",
            f"{r['iso_peak_far_MPa']:.2f}",
            f"{100 * r['iso_loss_far']:.1f}",
            f"{r['iso_peak_nofar_MPa']:.2f}",
            f"{100 * r['iso_loss_nofar']:.1f}",
            f"{100 * r['broken_fraction'][-1]:.0f} %",
            yes(r["fig1_claim"]),
            yes(r["fig3_claim"]),
        ]
    )


with open(case.path("comparison.csv"), "w", newline="") as fh:
    w = csv.writer(fh)
    w.writerow(head)
    for r in rows:
        w.writerow(cells(r))
with open(case.path("comparison.md"), "w") as fh:
    fh.write("| " + " | ".join(head) + " |\n|" + "---|" * len(head) + "\n")
    for r in rows:
        fh.write("| " + " | ".join(cells(r)) + " |\n")
both = [r["variant"] for r in rows if r["fig1_claim"] and r["fig3_claim"]]
write_summary(
    case.path("summary.json"),
    {
        "rows": rows,
        "reproduce_both_claims": both,
        "claims": {
            "fig1": f"isotropic stress loss after the peak < {DUCTILE:g} with far field and >= "
            f"{COLLAPSE:g} without",
            "fig3": f"softening index > {SOFTENING:g} at the lowest confinement and <= "
            f"{HARDENING:g} at the highest",
        },
    },
)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

fig, ax = plt.subplots(1, 3, figsize=(15, 4))
width = 0.8 / len(rows)
for k, r in enumerate(rows):
    x = np.arange(len(conf)) + k * width
    ax[0].bar(x, r["q_peak_MPa"], width, label=r["variant"])
    ax[1].bar(x, r["softening_index"], width, label=r["variant"])
    ax[2].bar(
        [k - 0.2, k + 0.2],
        [100 * r["iso_loss_far"], 100 * r["iso_loss_nofar"]],
        0.4,
        color=["tab:blue", "tab:red"],
        label=None if k else "with far field / without",
    )
for a in ax[:2]:
    a.set_xticks(np.arange(len(conf)) + 0.4 - width / 2, [f"{c:g} MPa" for c in conf])
    a.legend(fontsize=8)
ax[0].set_ylabel("peak q [MPa]")
ax[1].set_ylabel("softening index")
ax[1].axhline(SOFTENING, ls=":", c="k")
ax[1].axhline(HARDENING, ls="--", c="k")
ax[2].set_xticks(range(len(rows)), [r["variant"] for r in rows])
ax[2].set_ylabel("isotropic stress loss after peak [%]")
ax[2].axhline(100 * COLLAPSE, ls=":", c="k")
ax[2].legend(fontsize=8)
for a in ax:
    a.grid(alpha=0.3, axis="y")
fig.suptitle("soft-rock variants: Fig. 3 (triaxial) and Fig. 1 (isotropic)")
fig.tight_layout()
fig.savefig(case.path("comparison.png"), dpi=110)
case.print(
    "variants reproducing both claims: "
    + (", ".join(both) if both else "none")
    + "; "
    + "; ".join(
        f"{r['variant']}: Fig. 1 {'yes' if r['fig1_claim'] else 'no'}, Fig. 3 "
        f"{'yes' if r['fig3_claim'] else 'no'}"
        for r in rows
    )
)
