"""Contact laws ("species"), kept apart from particles. One module per law.

Every law is a Python object with
- ``params`` (float64 array) for particle-particle pairs and ``wall_params(material)``
  for particle-wall pairs,
- ``n_history`` values of per-pair state and ``history_flip`` (the sign each takes when
  the pair (i, j) is stored as (j, i)),
- ``interaction_range``: the largest surface gap (m) at which the law still acts
  (0 for touching contacts only; the neighbour search grows by it),
- two Numba kernels with one calling convention:

  ``pair_force(p, Ri, Rj, inv_mi, inv_mj, delta, n0, n1, n2, vn, vt0, vt1, vt2, dt, hist, k)``
  returns ``(fn, ft0, ft1, ft2, e_strain, d_normal, d_tangent)``: the normal force (N,
  compression positive) and tangential force (N) that particle i exerts on j, the strain
  energy stored in the pair (J), and the energy dissipated this step in the normal and
  tangential directions (J). ``delta`` is the overlap (m, negative for a gap), n the unit
  normal from i to j, vn the normal relative velocity of j's contact point with respect to
  i's (positive when separating), vt its tangential part, ``hist[k]`` the pair's state,
  updated in place. A wall is passed as ``Rj <= 0`` and ``inv_mj = 0``.

  ``pair_stiffness(p, Ri, Rj, delta)`` returns ``(kn, kt)`` in N/m, for the stable step.


A bonded law (``bonded = True``: the soft-rock ``BondDamageLaw``, ``femdem.dem.softrock``)
also passes relative rotations and returns pair moments, so it brings its own pair kernel
(``law.kernel``) and names its bond slots (``bond_slot``, ``bond_state_slot``) and break
modes (``break_modes``); its ``pair_force`` serves the particle-wall contacts.
"""

from .linear import LinearLaw
from .hertz import HertzMindlinLaw

__all__ = ["LinearLaw", "HertzMindlinLaw"]
