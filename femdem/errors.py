"""Errors femdem raises for bad input and for runs that go wrong, and the checks that name them."""

import difflib
import math

import numpy as np


class InputError(ValueError):
    """Bad input found before any long work starts. The message names the parameter and the fix."""


class InstabilityError(RuntimeError):
    """A run went unstable (energy created from nothing, or a non-finite state)."""


class StepOutgrownError(InstabilityError):
    """The contact network's stable step fell below a fixed dt (contacts stiffened). Raised
    at a list rebuild before any step is taken with it, so the state is intact: save it and
    go on with a smaller step."""


def check_known(owner, given, known):
    """Raise InputError if ``given`` (an iterable of names) holds a name not in ``known``."""
    known = list(known)
    for name in given:
        if name not in known:
            close = difflib.get_close_matches(name, known, n=1)
            hint = f" Did you mean '{close[0]}'?" if close else ""
            raise InputError(
                f"{owner}: unknown parameter '{name}'.{hint} Known parameters: "
                f"{', '.join(sorted(known))}."
            )


def positive(owner, name, value, allow_zero=False, allow_inf=False):
    """Return float(value), raising InputError unless it is finite and > 0 (or >= 0)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{owner}: '{name}' must be a number, got {value!r}.") from None
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise InputError(f"{owner}: '{name}' must be finite, got {v}.")
    if v < 0 or (v == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InputError(f"{owner}: '{name}' must be {bound}, got {v}.")
    return v


def in_range(owner, name, value, lo, hi):
    """Return float(value), raising InputError unless lo <= value <= hi."""
    v = float(value)
    if not (lo <= v <= hi):
        raise InputError(f"{owner}: '{name}' must lie in [{lo}, {hi}], got {v}.")
    return v


def finite_array(owner, name, arr, shape_tail=None):
    """Return ``arr`` as a C-contiguous float64 array, raising InputError on NaN/inf or a wrong
    shape."""
    a = np.ascontiguousarray(arr, dtype=np.float64)
    if shape_tail is not None and a.shape[1:] != tuple(shape_tail):
        raise InputError(
            f"{owner}: '{name}' must have shape (N, {', '.join(map(str, shape_tail))}), got "
            f"{a.shape}."
        )
    bad = ~np.isfinite(a)
    if bad.any():
        idx = (
            np.argwhere(bad.reshape(a.shape[0], -1).any(axis=1)).ravel()
            if a.ndim > 1
            else np.argwhere(bad).ravel()
        )
        raise InputError(
            f"{owner}: '{name}' holds NaN or infinite values at index {idx[:5].tolist()}"
            f"{' ...' if idx.size > 5 else ''}; fix the input that produced them."
        )
    return a
