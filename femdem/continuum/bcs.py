"""Boundary conditions of a continuum: one description, checked once for every back-end.

A condition names a boundary (a gmsh physical group, an FDM grid face) and says what holds
there. Units: m, Pa. Each back-end maps the checked list onto its own mesh; a name that the
mesh does not have is refused by the back-end, which knows its names.
"""

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

KINDS = ("fixed", "roller", "displacement", "traction", "absorbing")
_FORMS = {
    "fixed": '("fixed", name)',
    "roller": '("roller", name, axis) with axis 0, 1 or 2',
    "displacement": '("displacement", name, f) with f(x) -> (3, n) for points x (3, n), m',
    "traction": '("traction", name, t) with t a pressure p (Pa, t = -p n) or a 3-vector (Pa)',
    "absorbing": '("absorbing", name)',
}


@dataclass(frozen=True)
class BoundaryCondition:
    """What holds on boundary ``where``: ``kind`` one of KINDS and its ``value`` (roller: the
    held axis; displacement: f(x) -> (3, n), m; traction: pressure p (Pa, a float) or a
    traction vector (Pa, a (3,) array); fixed and absorbing: None)."""

    kind: str
    where: str
    value: object = None

    @property
    def is_pressure(self):
        """A traction given as a pressure along the inward normal."""
        return self.kind == "traction" and np.ndim(self.value) == 0


def boundary_conditions(bcs, owner):
    """The conditions ``bcs`` (tuples ``(kind, name[, value])`` or BoundaryCondition) checked
    and normalised, or an InputError naming the entry, what is wrong and the accepted form."""
    if isinstance(bcs, (str, BoundaryCondition)) or (
        isinstance(bcs, tuple) and bcs and isinstance(bcs[0], str)
    ):
        raise InputError(
            f'{owner}: \'bcs\' must be a list of conditions, e.g. [("fixed", "base")], '
            f"got the single entry {bcs!r}; wrap it in a list."
        )
    out = []
    for k, bc in enumerate(bcs):
        if isinstance(bc, BoundaryCondition):
            bc = (bc.kind, bc.where) + (() if bc.value is None else (bc.value,))
        if not isinstance(bc, (tuple, list)) or len(bc) < 2:
            raise InputError(
                f"{owner}: boundary condition {k} ({bc!r}) must be a tuple (kind, name[, value])."
            )
        kind, where, rest = bc[0], bc[1], tuple(bc[2:])
        if kind not in KINDS:
            raise InputError(
                f"{owner}: boundary condition {k} has unknown kind {kind!r}; kinds are "
                f"{', '.join(KINDS)}."
            )
        form = _FORMS[kind]
        if not isinstance(where, str):
            raise InputError(
                f"{owner}: boundary condition {k} ({kind}) names its boundary by a string, got "
                f"{where!r}; write {form}."
            )
        wants_value = kind in ("roller", "displacement", "traction")
        if len(rest) != int(wants_value):
            raise InputError(
                f"{owner}: boundary condition {k} ({kind} on '{where}') has {len(rest)} value(s); "
                f"write {form}."
            )
        value = rest[0] if rest else None
        if kind == "roller":
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, np.integer))
                or value not in (0, 1, 2)
            ):
                raise InputError(
                    f"{owner}: boundary condition {k} (roller on '{where}') has axis {value!r}; "
                    f"write {form}."
                )
            value = int(value)
        elif kind == "displacement" and not callable(value):
            raise InputError(
                f"{owner}: boundary condition {k} (displacement on '{where}') needs a function, "
                f"got {value!r}; write {form}."
            )
        elif kind == "traction":
            try:
                t = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                t = None
            if t is None or t.shape not in ((), (3,)) or not np.all(np.isfinite(t)):
                raise InputError(
                    f"{owner}: boundary condition {k} (traction on '{where}') has value {value!r}; "
                    f"write {form}."
                )
            value = float(t) if t.ndim == 0 else t
        out.append(BoundaryCondition(kind, where, value))
    return out
