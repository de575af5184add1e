"""One phase timer for every layer: the DEM, the continuum back-ends, the coupling, output."""

import statistics

from .errors import InputError

# neighbours: list rebuilds; pairs: pair forces; walls: wall contacts, motion and servos;
# integrate: gathering and the leapfrog update; ledger: the energy books and checks;
# continuum: the far field's steps and solves; exchange: locating shell points and handing
# forces and displacements across; multipliers: the bridging tie's solve; output: history
# rows, snapshots, fields
PHASES = (
    "neighbours",
    "pairs",
    "walls",
    "integrate",
    "ledger",
    "continuum",
    "exchange",
    "multipliers",
    "output",
)


class Timer(dict):
    """Wall time by phase (s), with the fixed names of ``PHASES`` (others are refused). One
    instance is shared by a DEM scene and the coupling that drives it."""

    def __init__(self):
        super().__init__({k: 0.0 for k in PHASES})

    def __setitem__(self, key, value):
        if key not in PHASES:
            raise InputError(f"Timer: unknown phase {key!r}; the phases are {', '.join(PHASES)}.")
        super().__setitem__(key, value)

    def reset(self):
        for k in PHASES:
            self[k] = 0.0

    def total(self):
        return float(sum(self.values()))

    def over_ranks(self, comm):
        """{phase: {"min", "mean", "max"}} over the ranks of ``comm`` (collective)."""
        rows = comm.allgather(dict(self))
        return {
            k: {
                "min": min(r[k] for r in rows),
                "mean": statistics.fmean(r[k] for r in rows),
                "max": max(r[k] for r in rows),
            }
            for k in PHASES
        }

    def report(self, wall=None, comm=None, steps=None, particles=None):
        """A table: seconds and share per phase (of ``wall`` if given, with the time no phase
        took as "other"); with ``comm`` of more than one rank, the min/mean/max over ranks
        (collective then). ``steps`` and ``particles`` add a particle-steps/s line."""
        spread = self.over_ranks(comm) if comm is not None and comm.size > 1 else None
        total = self.total()
        ref = wall if wall else (total or 1e-300)
        head = f"{'phase':<12}{'time [s]':>10}{'share':>8}" + (
            "   min / max over ranks [s]" if spread else ""
        )
        lines = [head]
        for k in PHASES:
            if self[k] == 0.0 and not (spread and spread[k]["max"] > 0):
                continue
            line = f"{k:<12}{self[k]:>10.3f}{100 * self[k] / ref:>7.1f}%"
            if spread:
                line += f"   {spread[k]['min']:.3f} / {spread[k]['max']:.3f}"
            lines.append(line)
        if wall:
            lines.append(f"{'other':<12}{wall - total:>10.3f}{100 * (wall - total) / ref:>7.1f}%")
        tail = f"{'total':<12}{(wall or total):>10.3f}"
        if steps and particles:
            rate = particles * steps / (wall or total or 1e-300)
            tail += f"   {steps} steps, {rate:.3g} particle-steps/s"
        lines.append(tail)
        return "\n".join(lines)
