"""The soft-rock model of Zheng, Previtali, Ciantia & Knappett (docs/theory.md, section 2), in one
place: the calibration data (``calibration``: the Maastricht PSD and ``SoftRock``), one bond's
damage-plasticity update (``bond``) and the contact law with its pair kernel (``law``). Imports
go one way: law -> bond, calibration; nothing here imports the sample generator or the
simulation."""

from .calibration import MAASTRICHT_PSD, SoftRock
from .law import BondDamageLaw

__all__ = ["MAASTRICHT_PSD", "SoftRock", "BondDamageLaw"]
