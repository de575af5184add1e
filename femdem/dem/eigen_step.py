"""The stable step from the contact network's largest eigenfrequency, found by power iteration.

Gershgorin's theorem (``kernels.stiffness_rows``) bounds the largest eigenvalue of
M^-1/2 K M^-1/2 by a row sum of absolute values, which for a packing with six or seven
contacts a grain lies well above the eigenvalue itself. Here the same network (every pair
within the list's reach counted as a contact, with the largest stiffness its law may give it
before the next list rebuild, and the walls within the skin) is applied as the operator it is:
for a pair with unit normal n (i to j), the relative displacement of the two contact points

    delta = u_j - u_i + r_j n x theta_j + r_i n x theta_i

loads the spring kn n n^T + kt (I - n n^T), whose force acts on both grains and, through
their radii, on their spins; a bond also has bending and twisting springs (N m / rad) on the
relative rotation theta_j - theta_i. A wall is a pair whose other side does not move. Power
iteration on M^-1/2 K M^-1/2 gives its Rayleigh quotient, which approaches the largest
eigenvalue from below; ``MARGIN`` covers what the iterations leave.
"""

import math

import numpy as np
from numba import njit

from .binding import bind, unbound
from .walls import GAP, wall_contact_function

ITERATIONS = 40
MARGIN = 0.1  # the Rayleigh quotient after ITERATIONS, raised by this fraction

# the names ``bind`` gives ``_network_apply``: the law's springs of a pair (kn, kt, kb, ktw)
# and its ``pair_stiffness`` (kn, kt; a grain against a wall with Rj = -1), and the walls'
# ``wall_contact`` (walls.wall_contact_function)
pair_springs = pair_stiffness = wall_contact = unbound


@njit(cache=True)
def springs_from_stiffness(p, Ri, Rj, delta):
    """A law without spin springs: its ``pair_stiffness`` (kn, kt, N/m) and no bending or
    twisting stiffness."""
    kn, kt = pair_stiffness(p, Ri, Rj, delta)
    return kn, kt, 0.0, 0.0


def _network_apply(
    p,
    wparams,
    wkind,
    wgeom,
    wvel,
    x,
    r,
    sm,
    si,
    share,
    row_start,
    nbr,
    reach,
    wall_reach,
    n_walled,
    X,
    Y,
):
    """Y = S K S X over the grains' translations and rotations (X, Y: (n, 6)), S = diag of
    ``sm`` = sqrt(1 / m) and ``si`` = sqrt(1 / I) (zero for a fixed, driven or spin-locked
    degree of freedom); walls act on the first ``n_walled`` rows (a spread scene's owned
    grains: its ghosts meet the walls on their owner's rank)."""
    n = r.shape[0]
    Y[:] = 0.0
    for i in range(n):
        for k in range(row_start[i], row_start[i + 1]):
            j = nbr[k]
            d0 = x[j, 0] - x[i, 0]
            d1 = x[j, 1] - x[i, 1]
            d2 = x[j, 2] - x[i, 2]
            dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            delta = r[i] + r[j] - dist
            if delta <= -reach or dist == 0.0:
                continue
            n0, n1, n2 = d0 / dist, d1 / dist, d2 / dist
            kn, kt, kb, ktw = pair_springs(p, r[i], r[j], delta)
            sc = 0.5 * (share[i] + share[j])
            _pair_apply(
                i, j, n0, n1, n2, r[i], r[j], sc * kn, sc * kt, sc * kb, sc * ktw, sm, si, X, Y
            )
    for i in range(n_walled):
        for wi in range(wkind.shape[0]):
            delta, n0, n1, n2, a, b, c, part = wall_contact(
                wkind[wi], wgeom[wi], wvel[wi], x[i, 0], x[i, 1], x[i, 2], r[i]
            )
            delta += wgeom[wi, GAP]
            if delta <= -wall_reach:
                continue
            kn, kt = pair_stiffness(wparams[wi], r[i], -1.0, delta)
            _pair_apply(i, -1, n0, n1, n2, r[i], 0.0, kn, kt, 0.0, 0.0, sm, si, X, Y)


@njit(cache=True, inline="always")
def _pair_apply(i, j, n0, n1, n2, ri, rj, kn, kt, kb, ktw, sm, si, X, Y):
    """Add one pair's K S X to Y, scaled by S (j < 0: a wall, which does not move)."""
    ui0, ui1, ui2 = sm[i] * X[i, 0], sm[i] * X[i, 1], sm[i] * X[i, 2]
    ti0, ti1, ti2 = si[i] * X[i, 3], si[i] * X[i, 4], si[i] * X[i, 5]
    uj0 = uj1 = uj2 = tj0 = tj1 = tj2 = 0.0
    if j >= 0:
        uj0, uj1, uj2 = sm[j] * X[j, 0], sm[j] * X[j, 1], sm[j] * X[j, 2]
        tj0, tj1, tj2 = si[j] * X[j, 3], si[j] * X[j, 4], si[j] * X[j, 5]
    # rotations' part: n x (ri theta_i + rj theta_j)
    q0, q1, q2 = ri * ti0 + rj * tj0, ri * ti1 + rj * tj1, ri * ti2 + rj * tj2
    e0 = uj0 - ui0 + (n1 * q2 - n2 * q1)
    e1 = uj1 - ui1 + (n2 * q0 - n0 * q2)
    e2 = uj2 - ui2 + (n0 * q1 - n1 * q0)
    en = e0 * n0 + e1 * n1 + e2 * n2
    f0 = kt * e0 + (kn - kt) * en * n0  # K_c delta
    f1 = kt * e1 + (kn - kt) * en * n1
    f2 = kt * e2 + (kn - kt) * en * n2
    c0, c1, c2 = n1 * f2 - n2 * f1, n2 * f0 - n0 * f2, n0 * f1 - n1 * f0  # n x K_c delta
    # the bond's springs on the relative rotation
    w0, w1, w2 = tj0 - ti0, tj1 - ti1, tj2 - ti2
    wn = w0 * n0 + w1 * n1 + w2 * n2
    m0 = kb * w0 + (ktw - kb) * wn * n0
    m1 = kb * w1 + (ktw - kb) * wn * n1
    m2 = kb * w2 + (ktw - kb) * wn * n2
    Y[i, 0] -= sm[i] * f0
    Y[i, 1] -= sm[i] * f1
    Y[i, 2] -= sm[i] * f2
    Y[i, 3] -= si[i] * (ri * c0 + m0)
    Y[i, 4] -= si[i] * (ri * c1 + m1)
    Y[i, 5] -= si[i] * (ri * c2 + m2)
    if j >= 0:
        Y[j, 0] += sm[j] * f0
        Y[j, 1] += sm[j] * f1
        Y[j, 2] += sm[j] * f2
        Y[j, 3] += si[j] * (m0 - rj * c0)
        Y[j, 4] += si[j] * (m1 - rj * c1)
        Y[j, 5] += si[j] * (m2 - rj * c2)


def network_operator(law):
    """The compiled ``_network_apply`` for ``law``: its ``pair_springs`` if it has them (a law
    with spin springs), else its ``pair_stiffness`` without them; walls by ``pair_stiffness``."""
    springs = getattr(law, "pair_springs", None)
    if springs is None:
        springs = bind(springs_from_stiffness, "serial", pair_stiffness=law.pair_stiffness)
    return bind(
        _network_apply,
        "serial",
        pair_springs=springs,
        pair_stiffness=law.pair_stiffness,
        wall_contact=wall_contact_function(),
    )


def largest_eigenvalue(apply, start, active, iterations=ITERATIONS, dot=None):
    """Rayleigh quotient (1/s^2) after ``iterations`` of power iteration with ``apply(X, Y)``
    (Y = A X over (n, 6) arrays; A symmetric positive semi-definite) from ``start`` on the
    ``active`` degrees of freedom ((n, 6) bool), and the last iterate. ``dot(a, b)``: the
    scalar product (a spread scene's sums over its ranks; default the local one)."""
    dot = dot or (lambda a, b: float(np.sum(a * b)))
    X = start * active
    norm = math.sqrt(dot(X, X))
    if norm == 0.0:
        return 0.0, X
    X /= norm
    Y = np.empty_like(X)
    lam = 0.0
    for _ in range(iterations):
        apply(X, Y)
        lam = dot(X, Y)
        norm = math.sqrt(dot(Y, Y))
        if norm == 0.0:
            return 0.0, X
        X, Y = Y / norm, X
    return lam, X


def start_vector(ids):
    """The power iteration's start: pseudo-random values per grain drawn from its id, so a
    scene gives the same start in any row order and on any split over ranks ((n, 6))."""
    h = (
        np.asarray(ids, np.uint64)[:, None] * np.uint64(6) + np.arange(6, dtype=np.uint64)
    ) * np.uint64(2654435761)
    h ^= h >> np.uint64(13)
    h *= np.uint64(0x9E3779B97F4A7C15)
    h ^= h >> np.uint64(29)
    return (h % np.uint64(2**31)).astype(np.float64) / 2**30 - 1.0
