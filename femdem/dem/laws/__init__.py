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


What a law declares beside them, so that the engine has no law-specific branches:
- ``pair_kernel(parallel)``: the compiled kernel over all listed pairs, with one signature
  ``(params, x, v, w, r, inv_m, share, length_scale, row_start, nbr, hist, touch, cf, fi, ti,
  nci, events, reach, dt, bounds, out)``: j's side of each listed pair in ``cf[k]``
  (``kernels.N_CF``, written with ``write_pair_record``), i's side summed over its row into
  ``fi``, ``ti``, ``nci`` (``write_row_sums``, for every particle of the chunk); the base class
  gives the shared one (``kernels.pair_forces`` around ``pair_force``); a law with pair moments
  brings its own (the soft-rock ``BondDamageLaw``, ``femdem.dem.softrock``, whose ``pair_force``
  then serves the particle-wall contacts);
- ``output_slots``: the named per-chunk outputs its kernel fills (``kernels.OUTPUT_SLOTS``;
  the others stay zero);
- ``reads_length_scale``: whether its lengths (the soft rock's u_c, g_a, bond reach) follow
  each grain's ``Particles.length_scale`` (a graded sample); the Simulation refuses scales
  other than 1 for a law that does not, and grows the list's reach by the largest scale;
- ``pair_events``: whether the kernel flags pairs in ``events`` (then counted in the
  "events" slot), and ``attach(sim)``: the ``LawState`` that keeps what the law holds per
  simulation beyond the pair history and handles those events after the step (the soft
  rock's ``BondBook``: bond counts, broken-bond records, spin locks).
"""

from .hertz import HertzMindlinLaw
from .linear import LinearLaw

__all__ = ["LinearLaw", "HertzMindlinLaw"]
