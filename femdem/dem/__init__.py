"""The discrete-element core: particles, contact laws, walls, neighbour search, integration.

Conventions for the whole package: SI units; contact normal forces are positive in
compression; the contact normal n points from particle i to particle j (or to the wall).
"""

from .fixes import DeadLoad, Fix
from .laws import HertzMindlinLaw, LinearLaw
from .particles import DRIVEN, FIXED, SPIN_LOCKED, Particles
from .servo import Servo
from .simulation import Simulation
from .softrock import BondDamageLaw, SoftRock
from .walls import Cylinder, Plane, Revolution, Wall

__all__ = [
    "Particles",
    "FIXED",
    "SPIN_LOCKED",
    "DRIVEN",
    "LinearLaw",
    "HertzMindlinLaw",
    "BondDamageLaw",
    "SoftRock",
    "Plane",
    "Cylinder",
    "Revolution",
    "Wall",
    "Servo",
    "DeadLoad",
    "Fix",
    "Simulation",
]
