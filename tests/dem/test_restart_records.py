"""The restart format: every component of a Simulation saves a versioned record, and a record
of another version (or with other fields), or a state saved before the records (one dict of
every attribute), is refused by name; a state of this version resumes bit for bit."""

import pickle

import numpy as np
import pytest
from test_stepping import bonded_scene, linear_scene

from femdem.dem import Simulation
from femdem.errors import InputError
from femdem.io import records


def test_a_record_reads_back_and_other_versions_or_fields_are_refused_by_name():
    rec = records.make("walls", 2, {"a": 1, "b": np.arange(3)})
    assert records.version_of(rec) == 2 and records.version_of({"a": 1}) == 0
    got = records.read(rec, "walls", 2, ("a", "b"))
    assert sorted(got) == ["a", "b"] and np.array_equal(got["b"], np.arange(3))
    with pytest.raises(InputError, match="walls record is version 2, this femdem reads version 3"):
        records.read(rec, "walls", 3)
    with pytest.raises(InputError, match=r"walls record \(version 2\) lacks c; has b besides"):
        records.read(rec, "walls", 2, ("a", "c"))
    with pytest.raises(InputError, match="a walls record stands where the servos record belongs"):
        records.read(rec, "servos", 2)
    with pytest.raises(ValueError, match="may not be named"):
        records.make("walls", 1, {"version": 3})


@pytest.mark.parametrize("scene", [linear_scene, bonded_scene], ids=["linear", "bonded"])
def test_every_attribute_of_a_stepped_simulation_is_in_a_component(scene):
    """A new attribute must be given a component (Simulation.RESTART), or it would travel as a
    script's own; the bonded scene's one script attribute is the test scene's count."""
    sim = scene()
    sim.run(300)
    state = sim.__getstate__()
    assert set(state) == set(Simulation.RESTART) | {"script"}
    assert sorted(state["script"]) == ([] if scene is linear_scene else ["bonds_installed"])
    for name, (version, attrs) in Simulation.RESTART.items():
        assert state[name]["component"] == name and state[name]["version"] == version
        assert set(state[name]) - set(records.RESERVED) == set(attrs), name


def _resumed(state, n):
    sim = Simulation.__new__(Simulation)
    sim.__setstate__(pickle.loads(pickle.dumps(state)))
    sim.run(n)
    return sim


def test_a_component_of_another_version_or_a_state_before_the_records_is_refused_by_name():
    ref, sim = bonded_scene(), bonded_scene()
    ref.run(700)
    sim.run(400)
    state = sim.__getstate__()
    later = {**state, "walls": {**state["walls"], "version": state["walls"]["version"] + 1}}
    with pytest.raises(
        InputError,
        match="Simulation checkpoint: its walls record is version 2, this femdem reads version 1",
    ):
        _resumed(later, 1)
    less = {**state, "list": {k: v for k, v in state["list"].items() if k != "_chunks"}}
    with pytest.raises(InputError, match=r"its list record \(version 1\) lacks _chunks"):
        _resumed(less, 1)  # (a field renamed or dropped since: refused, not patched)
    # the layout before the records: one dict of every attribute
    flat = {
        k: v for name, rec in state.items() for k, v in rec.items() if k not in records.RESERVED
    }
    with pytest.raises(InputError, match="saved before the restart records"):
        _resumed(flat, 1)
    got = _resumed(state, 300)
    for k in ("x", "v", "w"):
        assert np.array_equal(getattr(got.p, k), getattr(ref.p, k)), k
    assert np.array_equal(got.hist, ref.hist) and got.energy_balance() == ref.energy_balance()
