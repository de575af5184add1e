"""Every numeric argument of every case, fed bad values (zero, negative, NaN, inf, huge,
tiny) alone and in pairs: the case refuses by name within seconds (non-zero exit, the flag
in the message, no traceback) or runs its smoke size to the end with finite figures.

`make test` draws a bounded number of examples (``FEMDEM_ARGUMENT_EXAMPLES``, default 30);
the whole sweep, every case x argument x value once, runs with
``FEMDEM_ARGUMENT_SWEEP=<report.json> .venv/bin/python -m pytest
tests/cases/test_argument_properties.py`` and writes its counts to that file."""

import glob
import json
import math
import os
import subprocess
import sys
import tempfile
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CASES = [
    "bench_continuum",
    "bench_dem",
    "bench_pile",
    "chung_ooi",
    "coupled_block",
    "demo_box",
    "graded_cube",
    "isotropic",
    "pile",
    "triaxial",
    "variants",
    "wave_reflection",
]
VALUES = {
    "float": ["0", "-1", "nan", "inf", "-inf", "1e300", "1e-300"],
    "int": ["0", "-1", "nan", "1e300", "1000000000000"],
    # S_min:S_max[:r_fine] (femdem.io.arguments.grade_spec)
    "grade": ["0:2", "2:1", "nan:2", "1:inf", "1:100", "2:4:-1", "2", "1:2:3:4", "a:b"],
}
REFUSE_S = 60.0  # a refusal: well under this on the slowest machine seen (measured in the sweep)
RUN_S = 900.0  # a smoke run that was accepted
SWEEP = os.environ.get("FEMDEM_ARGUMENT_SWEEP")
# arguments that only choose output or a folder, or that a smoke run fixes by itself
SKIP = {"--out", "--samples", "--checkpoint-every"}


def env():
    return dict(os.environ, PYTHONPATH=ROOT, FEMDEM_PROGRESS="0", OMP_WAIT_POLICY="PASSIVE")


def numeric_arguments():
    """(case, flag, type) for every int or float option of every case, from the cases themselves
    (Case.arguments through FEMDEM_LIST_ARGUMENTS)."""
    rows = []
    for name in CASES:
        path = os.path.join(tempfile.gettempdir(), f"femdem_args_{os.getpid()}_{name}.json")
        res = subprocess.run(
            [sys.executable, os.path.join(ROOT, "cases", f"{name}.py")],
            cwd=ROOT,
            env=dict(env(), FEMDEM_LIST_ARGUMENTS=path),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert res.returncode == 0, (name, res.stderr[-2000:])
        with open(path) as fh:
            for a in json.load(fh):
                if a["type"] in VALUES and a["flag"] not in SKIP and not a["choices"]:
                    rows.append((name, a["flag"], a["type"], a["nargs"]))
        os.remove(path)
    return rows


ARGS = numeric_arguments()


def finite_numbers(obj):
    """Every number in a summary, walked (False where any is NaN or infinite)."""
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return True
    if isinstance(obj, (int, float)):
        return math.isfinite(obj)
    if isinstance(obj, dict):
        return all(finite_numbers(v) for v in obj.values())
    if isinstance(obj, list):
        return all(finite_numbers(v) for v in obj)
    return True


def attempt(case, given_args, out):
    """Runs ``case --smoke --out out`` with ``given_args`` [(flag, value)]; returns (outcome,
    detail), outcome "refused" or "ran"; any other ending fails the calling test."""
    argv = [
        sys.executable,
        os.path.join(ROOT, "cases", f"{case}.py"),
        "--smoke",
        "--quiet",
        "--out",
        str(out),
    ]
    for flag, value, nargs in given_args:
        argv += [f"{flag}={value}"] if nargs is None else [flag, value]
    t0 = time.perf_counter()
    try:
        res = subprocess.run(
            argv, cwd=out, env=env(), capture_output=True, text=True, timeout=RUN_S
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"{' '.join(argv[1:])}: neither refused nor finished in {RUN_S:.0f} s")
    took = time.perf_counter() - t0
    cmd = " ".join(argv[2:])
    text = res.stdout + res.stderr
    assert "Traceback" not in text, f"{cmd}: a traceback\n{text[-3000:]}"
    if res.returncode != 0:
        last = [ln for ln in res.stderr.strip().splitlines() if ln.strip()][-1:] or [""]
        assert any(flag in text for flag, _, _ in given_args), (
            f"{cmd}: refused without naming the argument: {last[0]}"
        )
        assert took < REFUSE_S, f"{cmd}: refused only after {took:.0f} s: {last[0]}"
        return "refused", last[0]
    summaries = glob.glob(os.path.join(str(out), "**", "summary.json"), recursive=True)
    assert summaries, f"{cmd}: exit 0 but no summary.json"
    for s in summaries:
        with open(s) as fh:
            assert finite_numbers(json.load(fh)), f"{cmd}: a non-finite figure in {s}"
    return "ran", f"{took:.0f} s"


def test_every_case_lists_its_numeric_arguments():
    cases = {c for c, *_ in ARGS}
    # (its only option is --smoke)
    assert cases == set(CASES) - {"chung_ooi"}, sorted(set(CASES) ^ cases)
    assert len(ARGS) >= 50


one_bad = st.sampled_from(ARGS).flatmap(
    lambda a: st.tuples(st.just(a), st.sampled_from(VALUES[a[2]]))
)


@pytest.mark.skipif(bool(SWEEP), reason="the sweep below runs every value instead")
@settings(
    max_examples=int(os.environ.get("FEMDEM_ARGUMENT_EXAMPLES", "30")),
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(first=one_bad, second=st.one_of(st.none(), one_bad))
def test_bad_values_are_refused_by_name_or_run_to_finite_figures(tmp_path_factory, first, second):
    (case, flag, _, nargs), value = first
    given_args = [(flag, value, nargs)]
    if second is not None and second[0][0] == case and second[0][1] != flag:
        given_args.append((second[0][1], second[1], second[0][3]))
    attempt(case, given_args, tmp_path_factory.mktemp(case))


@pytest.mark.skipif(
    not SWEEP, reason="the whole sweep runs with FEMDEM_ARGUMENT_SWEEP=<report.json>"
)
def test_the_whole_sweep(tmp_path_factory):
    report, failures = [], []
    for case, flag, kind, nargs in ARGS:
        for value in VALUES[kind]:
            try:
                outcome, detail = attempt(
                    case, [(flag, value, nargs)], tmp_path_factory.mktemp(case)
                )
            except (AssertionError, pytest.fail.Exception) as e:
                outcome, detail = "FAILED", (str(e).splitlines() or [""])[0]
            report.append(
                {"case": case, "flag": flag, "value": value, "outcome": outcome, "detail": detail}
            )
            if outcome == "FAILED":
                failures.append(f"{case} {flag}={value}: {detail}")
            with open(SWEEP, "w") as fh:
                json.dump(
                    {
                        "runs": report,
                        "counts": {
                            k: sum(r["outcome"] == k for r in report)
                            for k in ("refused", "ran", "FAILED")
                        },
                    },
                    fh,
                    indent=1,
                )
    assert not failures, "\n".join(failures)
