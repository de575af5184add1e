"""The benchmarks' history CSV: one header, a row per figure, appended run after run."""

import csv

from femdem.io.history import BENCHMARK_FIELDS, append_benchmark


def test_rows_append_under_one_header(tmp_path):
    path = tmp_path / "logs" / "benchmarks.csv"
    append_benchmark(
        str(path),
        "bench_x",
        {"rate": (1.5e6, "1/s"), "share": (0.25, "1")},
        box_deck=2.1e7,
        command="a",
    )
    append_benchmark(str(path), "bench_x", {"rate": (1.6e6, "1/s")}, command="b")
    rows = list(csv.reader(open(path)))
    assert rows[0] == list(BENCHMARK_FIELDS) and len(rows) == 4
    got = [dict(zip(rows[0], r)) for r in rows[1:]]
    assert [(r["figure"], float(r["value"]), r["unit"]) for r in got] == [
        ("rate", 1.5e6, "1/s"),
        ("share", 0.25, "1"),
        ("rate", 1.6e6, "1/s"),
    ]
    assert (
        got[0]["box_deck_particle_steps_per_s"] == "2.1e+07"
        and got[2]["box_deck_particle_steps_per_s"] == ""
    )
    assert got[0]["command"] == "a" and got[0]["date"].endswith("Z")
