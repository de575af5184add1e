"""Restart records: each component of a run saves and reads its own versioned record.

A checkpoint holds one record per component: a Simulation's particles, neighbour list with
the contact histories, walls, fixes, ledger, law state and clock; a continuum's fields; a
coupling's exchange; the pile run's loop. A record is a dict of the component's fields with
two more keys, ``component`` (its name) and ``version`` (its layout). The reader takes the
versions it knows and refuses any other by name, with the version, instead of patching old
fields into new ones. Whoever changes a component's fields raises its version.

The records were given versions on 2026-12-24. A dict saved before then has none; it counts
as version 0, which no reader takes (a Simulation saved then is refused by name as it is
unpickled), so a checkpoint of before then is refused, never patched.
"""

from ..errors import InputError

RESERVED = ("component", "version")


def make(component, version, fields):
    """The record of ``component`` (str) at layout ``version`` (int) holding ``fields`` (dict)."""
    clash = [k for k in RESERVED if k in fields]
    if clash:
        raise ValueError(f"records.make: {component}'s fields may not be named {clash}.")
    return {"component": component, "version": int(version), **fields}


def version_of(record):
    """The layout version of ``record`` (0 for a dict saved before the records had one)."""
    return int(record.get("version", 0)) if isinstance(record, dict) else None


def read(record, component, version, names=None, where="checkpoint"):
    """The fields of ``record`` (a dict without the reserved keys), checked to be ``component``'s
    at ``version``; with ``names`` (an iterable), the fields must be exactly those. Anything
    else is refused by name, with the version found and the one read here."""
    if not isinstance(record, dict):
        raise InputError(
            f"{where}: its {component} record is a {type(record).__name__}, not a record; "
            "start the run afresh."
        )
    found = record.get("component", component)
    if found != component:
        raise InputError(
            f"{where}: a {found} record stands where the {component} record belongs; "
            "start the run afresh."
        )
    v = version_of(record)
    if v != version:
        raise InputError(
            f"{where}: its {component} record is version {v}, this femdem reads version {version}; "
            "start the run afresh, or resume with the femdem that wrote it."
        )
    fields = {k: val for k, val in record.items() if k not in RESERVED}
    if names is not None:
        names = set(names)
        missing, extra = sorted(names - set(fields)), sorted(set(fields) - names)
        if missing or extra:
            said = (
                (f"lacks {', '.join(missing)}" if missing else "")
                + ("; " if missing and extra else "")
                + (f"has {', '.join(extra)} besides" if extra else "")
            )
            raise InputError(
                f"{where}: its {component} record (version {v}) {said}: another femdem wrote it; "
                "start the run afresh, or resume with the femdem that wrote it."
            )
    return fields
