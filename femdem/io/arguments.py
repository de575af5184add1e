"""Argument types for the cases' parsers: a number is checked where it is read, so a bad one
is refused by argparse with the flag's name (``argument --rate: ...``), exit 2 and no
traceback, before any sample, mesh or step.

``number(float, lo=0, lo_open=True)`` is a positive float; ``count()`` an int of at least 1.
Each type keeps the name of the Python type it reads (``float`` / ``int``), which is how
``Case.arguments`` reports it to the property test of the cases' arguments."""

import argparse
import math


def number(kind=float, lo=None, hi=None, lo_open=False, hi_open=False, hint=""):
    """An argparse ``type=`` reading ``kind`` (float or int) that must be finite and lie in
    [lo, hi] (either end open with ``lo_open`` / ``hi_open``; None: unbounded). ``hint``:
    what to do instead, appended to the message."""

    def check(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected {'an integer' if kind is int else 'a number'}, got {text!r}"
            ) from None
        if kind is float and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
        low = lo is not None and (value <= lo if lo_open else value < lo)
        high = hi is not None and (value >= hi if hi_open else value > hi)
        if low or high:
            raise argparse.ArgumentTypeError(
                f"must be {_range(lo, hi, lo_open, hi_open)}, got {text}"
                + (f": {hint}" if hint else "")
            )
        return value

    check.__name__ = kind.__name__
    return check


def _range(lo, hi, lo_open, hi_open):
    if hi is None:
        return f"{'>' if lo_open else '>='} {lo:g}"
    if lo is None:
        return f"{'<' if hi_open else '<='} {hi:g}"
    return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


def positive(hi=None, hint=""):
    """A float > 0 (and at most ``hi``)."""
    return number(float, lo=0.0, lo_open=True, hi=hi, hint=hint)


def count(lo=1, hi=None, hint=""):
    """An int of at least ``lo`` (and at most ``hi``)."""
    return number(int, lo=lo, hi=hi, hint=hint)


def machine_memory():
    """This machine's physical memory, bytes (None where the system does not say)."""
    import os

    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def fits_in_memory(count, bytes_each, share=0.5):
    """Whether ``count`` items of ``bytes_each`` take at most ``share`` of this machine's memory
    (True where the memory is unknown), and that memory in bytes."""
    memory = machine_memory()
    return (memory is None or count * bytes_each <= share * memory), memory


def grade_spec(scale=None, fine=None):
    """An argparse ``type=`` reading ``S_min:S_max[:r_fine]`` (a graded zone: grains at S_min
    near the axis, S_max beyond; r_fine in D): returns (S_min, S_max, r_fine or None). Each S
    must lie in ``scale``'s range (a ``number`` check, default (0, 20]) with S_min <= S_max <=
    8 S_min, and r_fine in ``fine``'s (default (0, 100])."""
    scale = scale or number(float, lo=0.0, lo_open=True, hi=20.0)
    fine = fine or positive(hi=100.0)

    def check(text):
        parts = str(text).split(":")
        if len(parts) not in (2, 3):
            raise argparse.ArgumentTypeError(
                f"expected S_min:S_max or S_min:S_max:r_fine (e.g. 1:2 or 1:2:1.5), got {text!r}"
            )
        try:
            s_min, s_max = scale(parts[0]), scale(parts[1])
            r_fine = fine(parts[2]) if len(parts) == 3 else None
        except argparse.ArgumentTypeError as e:
            raise argparse.ArgumentTypeError(f"{e} (in {text!r})") from None
        if not s_min <= s_max <= 8.0 * s_min:
            raise argparse.ArgumentTypeError(
                f"S_max must lie between S_min and 8 S_min, got {text!r}"
            )
        return s_min, s_max, r_fine

    check.__name__ = "grade"
    return check
