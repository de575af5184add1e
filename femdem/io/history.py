"""Time histories (CSV) and run summaries (JSON)."""

import csv
import json
import os

import numpy as np


class History:
    """Rows of named scalars, flushed to ``path`` as CSV on every ``record`` (nothing is lost
    when a run stops early)."""

    def __init__(self, path):
        self.path = path
        self.rows = []
        self._fh = None
        self._writer = None
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)

    def record(self, **values):
        row = {k: float(v) for k, v in values.items()}
        if self._writer is None:
            self._fh = open(self.path, "w", newline="")
            self._writer = csv.DictWriter(self._fh, fieldnames=list(row))
            self._writer.writeheader()
        self._writer.writerow(row)
        self._fh.flush()
        self.rows.append(row)

    def column(self, name):
        return np.array([r[name] for r in self.rows])

    def close(self):
        if self._fh is not None:
            self._fh.close()


def _plain(obj):
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return obj


def write_summary(path, summary):
    """Write a dict of figures as indented JSON."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as fh:
        json.dump(_plain(summary), fh, indent=2, sort_keys=False)
        fh.write("\n")


BENCHMARK_FIELDS = (
    "date",
    "commit",
    "case",
    "figure",
    "value",
    "unit",
    "box_deck_particle_steps_per_s",
    "command",
)


def append_benchmark(path, case, figures, box_deck=None, command=None):
    """Append one row per figure to the benchmarks' history CSV ``path`` (made with its header
    if missing): the date (UTC), the code's commit (where git knows it), the case, the figure's
    name, value and unit (``figures``: {name: (value, unit)}), the machine's box-deck rate that
    hour and the command. docs/performance.md keeps the current figures; this file keeps them
    all, so that a figure's history can be plotted against the machine's speed."""
    import subprocess
    import sys
    import time

    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            cwd=os.path.dirname(os.path.abspath(__file__)),
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    new = not os.path.exists(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "a", newline="") as fh:
        w = csv.writer(fh)
        if new:
            w.writerow(BENCHMARK_FIELDS)
        for name, (value, unit) in figures.items():
            w.writerow(
                [
                    time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                    commit,
                    case,
                    name,
                    f"{value:.6g}",
                    unit,
                    "" if box_deck is None else f"{box_deck:.6g}",
                    command or " ".join(sys.argv),
                ]
            )
