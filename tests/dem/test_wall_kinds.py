"""Wall kinds are plug-ins: a kind registered from a module outside femdem
(tests/shared/sphere_wall.py: a spherical bowl, its contact function and one register_kind
call) is stepped by the compiled kernels like a built-in one.

The scenes run in a fresh process: a registered kind changes the walls' dispatcher, so every
kernel is bound anew, and this test's process keeps the kernels of the suite's other tests."""

import json
import os
import subprocess
import sys

import pytest

from femdem.dem.walls import (
    CYLINDER,
    PLANE,
    REVOLUTION,
    Cylinder,
    Plane,
    Revolution,
    kinds,
    register_kind,
)
from femdem.errors import InputError

SHARED = os.path.join(os.path.dirname(os.path.dirname(__file__)), "shared")

SCENES = r"""
import json, sys
import numpy as np
from femdem.dem import LinearLaw, Particles, Plane, Simulation
from femdem.dem.walls import kinds, register_kind
from sphere_wall import SPHERE, Sphere

R, r, g = 2e-3, 0.1e-3, 1000.0   # (a strong gravity: the scenes take milliseconds)
law = lambda: LinearLaw(E_mod=1e8, kappa=2.0, mu=0.0)
out = {"kind": SPHERE, "kinds": [c.__name__ for c in kinds()], "again": register_kind(Sphere, None)}

# a grain dropped on the bowl's axis meets its lowest point as it would meet a plane there
def drop(wall):
    p = Particles(np.array([[0.0, 0.0, -R + 3 * r]]), np.array([r]), density=2556.0)
    sim = Simulation(p, law(), [wall], gravity=(0, 0, -g), local_damping=0.0, dt=2e-7)
    zs = []
    for _ in range(40):
        sim.run(500)
        zs.append(float(sim.p.x[0, 2]))
    return zs, sim
za, bowl = drop(Sphere([0, 0, 0], R))
zb, flat = drop(Plane([0, 0, -R], [0, 0, 1]))
out["drop_bowl"], out["drop_plane"] = za, zb
out["force_bowl"], out["force_plane"] = bowl.walls[0].force.tolist(), flat.walls[0].force.tolist()

# a grain let go on the bowl's side slides without friction round the bottom and back: it stays
# in the bowl, and its books close to an error of first order in dt (it lands on the wall
# within a step, as on a plane)
def slide(dt):
    p = Particles(np.array([[0.6, 0.0, -0.8]]) * (R - 1.05 * r), np.array([r]), density=2556.0)
    sim = Simulation(p, law(), [Sphere([0, 0, 0], R)], gravity=(0, 0, -g), local_damping=0.0, dt=dt)
    xs = []
    for _ in range(60):
        sim.run(int(round(2e-4 / dt)))
        xs.append(float(sim.p.x[0, 0]))
    return xs, sim
xs, sim = slide(2e-7)
out["side_x"] = xs
out["radius_from_centre"] = float(np.linalg.norm(sim.p.x[0]))
scale = float(sim.p.m[0] * g * 0.8 * R)   # (the potential energy it can lose)
out["created_relative"] = [abs(sim.energy_balance()["created"]) / scale,
                           abs(slide(1e-7)[1].energy_balance()["created"]) / scale]

# as many kinds as the dispatcher holds, then one more is refused by name
class Extra(Sphere):
    pass
for k in range(len(kinds()), 8):
    register_kind(type(f"Extra{k}", (Extra,), {}), sys.modules["sphere_wall"].sphere_contact)
try:
    register_kind(type("OneTooMany", (Extra,), {}), sys.modules["sphere_wall"].sphere_contact)
    out["refused"] = ""
except Exception as e:
    out["refused"] = str(e)
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def scenes():
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([SHARED, os.environ.get("PYTHONPATH", "")]))
    res = subprocess.run(
        [sys.executable, "-c", SCENES], capture_output=True, text=True, env=env, timeout=1200
    )
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_the_built_in_kinds_keep_their_numbers():
    assert kinds()[:3] == [Plane, Cylinder, Revolution]
    assert (Plane.kind, Cylinder.kind, Revolution.kind) == (PLANE, CYLINDER, REVOLUTION)
    assert register_kind(Plane, None) == PLANE  # (registered already: its own number back)


def test_a_kind_that_is_not_a_wall_or_has_no_compiled_contact_is_refused():
    with pytest.raises(InputError, match="'cls' must be a subclass"):
        register_kind(dict, None)

    class Loose(Plane):
        pass

    with pytest.raises(InputError, match="'contact' must be a Numba function"):
        register_kind(Loose, lambda *a: None)


def test_a_kind_from_another_module_takes_the_next_number(scenes):
    assert scenes["kind"] == 3 == scenes["again"]
    assert scenes["kinds"][:4] == ["Plane", "Cylinder", "Revolution", "Sphere"]


def test_a_grain_dropped_in_the_bowl_meets_it_as_a_plane_at_its_bottom(scenes):
    a, b = scenes["drop_bowl"], scenes["drop_plane"]
    k = a.index(min(a))
    assert max(a[k:]) > min(a) + 5e-6  # it fell onto the wall and bounced back up
    assert a == pytest.approx(b, rel=0, abs=1e-15)
    assert scenes["force_bowl"] == pytest.approx(scenes["force_plane"], rel=1e-12, abs=0)


def test_a_grain_slides_round_the_bowl_and_back_with_its_books_closed(scenes):
    xs = scenes["side_x"]
    assert min(xs) < 0 < max(xs)  # round the bottom to the other side
    assert scenes["radius_from_centre"] < 2e-3  # inside the bowl
    e1, e2 = scenes["created_relative"]
    assert e1 < 1e-3 and e2 < 0.6 * e1


def test_more_kinds_than_the_dispatcher_holds_are_refused_by_name(scenes):
    assert "8 wall kinds are registered already" in scenes["refused"]
