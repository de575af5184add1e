"""The soft-rock bond of Zheng & Ciantia (damage-plasticity parallel bond): one bond's
constitutive update (docs/theory.md, section 2): the bond geometry and the return mapping that
the bonded contact law (``femdem.dem.softrock.law``) calls for every intact bond.

Conventions: N > 0 in tension (a bond carries both signs); u_n is the bond's elongation (m),
u_s its shear displacement (m), theta_b its bending rotation (rad), both vectors in the
contact plane given by their three global components (the update depends on their
magnitudes and directions only, so it needs no basis of the plane). M is the bending moment
(N m) and M̆ = M / R̄ the moment in force units.

Choices where the paper is silent:
- Every strength and every force is scaled by the same g(D) (1 - D, see below), so N/N̄, V/V̄
  and M̆/M̃ do not depend on D: the yield surface is fixed in the undamaged ("effective")
  forces Ne = N / g(D),
  and the return mapping runs there; damage only scales the forces handed on. The damage
  terms therefore drop out of the consistency condition exactly.
- D = 1 - exp(-(k_n + k_s + k_b)) with accumulated plastic path lengths k_n = sum |du_n^p| /
  u_c (u_c_t for tensile, u_c_c for compressive increments), k_s = sum |du_s^p| / u_c_s,
  k_b = sum |dtheta_b^p| / theta_c, so that D never decreases (|u^p| itself can shrink when
  the flow reverses).
- Closest-point projection in the metric of the elastic stiffness, by damped Newton on the
  normalised forces (n, v, m) and the plastic multiplier, m held at 0 where the closest
  point's m is negligible (``_corner_holds``), converged when the residuals meet their
  tolerance or the step no longer moves the point; if Newton does not converge, a radial
  return (bisection along the ray from the origin, on which f increases monotonically)
  always ends on the surface.
- Force continuity at the break: forces and strengths carry g(D) = 1 - D up to D = 0.98;
  over the last percent before the break (D = 0.99) g falls linearly from 0.02 to 0, so the
  bond hands over no force jump when it breaks (with a bare 1 - D the last 1 % of the
  effective force would vanish at once). The fracture energy changes by 0.4 %.
- Dissipation of a step: the work of the mean of the old and new forces on the increments
  less the change of stored energy g(D) psi. This is the DEM ledger's trapezoid rule, so a
  bonded scene's ledger closes; a single step larger than the whole elastic range can come
  out slightly negative by this rule (the running total stays positive in the tests).
"""

import math

import numpy as np
from numba import njit

from ...errors import positive

# parameter layout of one bond: stiffnesses and geometry, the material (strengths, their
# inverses, softening lengths), then derived per-bond values (``set_geometry``): compliances
# 1/kn, 1/ks, R̄^2/kb and of the twist, M̆'s growth per rotation kb/R̄, the inverse strengths
# 1/N̄ (tension, compression), 1/V̄, 1/M̄ (1/N). The elastic step then divides by nothing.
(
    P_KN,
    P_KS,
    P_KB,
    P_A,
    P_I,
    P_RB,
    P_ST,
    P_SC,
    P_C,
    P_UCT,
    P_UCC,
    P_UCS,
    P_THC,
    P_IST,
    P_ISC,
    P_IC,
    P_CN,
    P_CS,
    P_CB,
    P_CT,
    P_KB_RB,
    P_INT,
    P_INC,
    P_IV,
    P_IM,
    N_P,
) = range(26)
# state layout: effective forces Ne, Ve(3), M̆e(3); accumulated damage measures; D; plastic
# displacements u_n^p, u_s^p(3), theta_b^p(3) (vectors: global components)
(
    S_N,
    S_V0,
    S_V1,
    S_V2,
    S_M0,
    S_M1,
    S_M2,
    S_KN,
    S_KS,
    S_KB,
    S_D,
    S_UNP,
    S_USP0,
    S_USP1,
    S_USP2,
    S_THP0,
    S_THP1,
    S_THP2,
    N_S,
) = range(19)
D_BREAK = 0.99
D_FADE = 0.98  # from here to D_BREAK the remaining force fades linearly to zero


@njit(cache=True, inline="always")
def degradation(D):
    """The factor g(D) on the bond's forces and strengths: 1 - D, faded to 0 at the break."""
    if D <= D_FADE:
        return 1.0 - D
    if D >= D_BREAK:
        return 0.0
    return (1.0 - D_FADE) * (D_BREAK - D) / (D_BREAK - D_FADE)


def bond_params(
    R1,
    R2,
    E_bond,
    kappa_bond,
    sigma_t,
    sigma_c,
    cohesion,
    u_c,
    theta_c,
    lam=1.0,
    u_c_compression=None,
    u_c_shear=None,
):
    """Parameters of the bond between radii R1, R2 (m): R̄ = lam min(R1, R2), A = pi R̄^2,
    I = pi R̄^4 / 4; k̄n = E_bond / (R1 + R2) per area, k̄s = k̄n / kappa_bond, bending
    k_b0 = k̄n I. Strengths in Pa, softening lengths in m (u_c for tension and, unless given,
    compression and shear), theta_c in rad."""
    for name, val in [
        ("R1", R1),
        ("R2", R2),
        ("E_bond", E_bond),
        ("kappa_bond", kappa_bond),
        ("sigma_t", sigma_t),
        ("sigma_c", sigma_c),
        ("cohesion", cohesion),
        ("u_c", u_c),
        ("theta_c", theta_c),
        ("lam", lam),
    ]:
        positive("bond_params", name, val)
    p = np.zeros(N_P)
    set_material(
        p,
        sigma_t,
        sigma_c,
        cohesion,
        u_c,
        positive("bond_params", "u_c_compression", u_c_compression) if u_c_compression else u_c,
        positive("bond_params", "u_c_shear", u_c_shear) if u_c_shear else u_c,
        theta_c,
    )
    set_geometry(p, R1, R2, E_bond, kappa_bond, lam)
    return p


@njit(cache=True, inline="always")
def set_material(p, sigma_t, sigma_c, cohesion, u_c_t, u_c_c, u_c_s, theta_c):
    """Fill a bond's material slots: strengths (Pa), softening lengths (m) and theta_c (rad)."""
    p[P_ST], p[P_SC], p[P_C] = sigma_t, sigma_c, cohesion
    p[P_IST], p[P_ISC], p[P_IC] = 1.0 / sigma_t, 1.0 / sigma_c, 1.0 / cohesion
    p[P_UCT], p[P_UCC], p[P_UCS], p[P_THC] = u_c_t, u_c_c, u_c_s, theta_c


@njit(cache=True, inline="always")
def set_geometry(p, R1, R2, E_bond, kappa_bond, lam):
    """Fill the per-bond slots of ``p`` (whose material slots are set) for radii R1, R2 (m):
    R̄ = lam min(R1, R2), A = pi R̄^2, I = pi R̄^4 / 4, k̄n = E_bond / (R1 + R2) per area,
    kn = k̄n A, ks = kn / kappa_bond, kb = k̄n I (N/m, N/m, N m/rad), and the derived values."""
    rb = lam * min(R1, R2)
    A = math.pi * rb * rb
    kna = E_bond / (R1 + R2)
    kn = kna * A
    cn = 1.0 / kn
    inv_a = cn * kna
    p[P_KN], p[P_KS], p[P_KB] = kn, kn / kappa_bond, 0.25 * kn * rb * rb
    p[P_A], p[P_I], p[P_RB] = A, 0.25 * A * rb * rb, rb
    p[P_CN], p[P_CS], p[P_CB] = cn, kappa_bond * cn, 4.0 * cn  # R̄^2 / kb = 4 / kn
    p[P_CT] = 2.0 * math.pi * kappa_bond * cn * inv_a  # 1 / (ks R̄^2 / 2)
    p[P_KB_RB] = 0.25 * kn * rb
    p[P_INT], p[P_INC], p[P_IV] = inv_a * p[P_IST], inv_a * p[P_ISC], inv_a * p[P_IC]
    p[P_IM] = 4.0 * inv_a * p[P_IST]  # R̄^2 / (sigma_t I)


def new_state():
    """The state of an unloaded, undamaged bond."""
    return np.zeros(N_S)


@njit(cache=True)
def _f(n, v, m):
    """Yield function in normalised forces (n signed, v, m >= 0); +inf outside |n| < 1."""
    q = (1.0 - n) * (1.0 + n)  # 1 - n^2 without its cancellation near |n| = 1
    if q <= 0.0:
        return np.inf
    return m**1.001 + v**4 / q - q


@njit(cache=True)
def _radial(nt, vt, mt, tol=1e-16):
    """The scale a in (0, 1] with f(a nt, a vt, a mt) = 0 (f grows along the ray), to ``tol``."""
    lo, hi = 0.0, 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _f(mid * nt, mid * vt, mid * mt) > 0.0:
            hi = mid
        else:
            lo = mid
        if hi - lo < tol:
            break
    return lo


@njit(cache=True)
def _radial_start(nt, vt, mt):
    """A start for the closest-point search: the scale a of the trial on the ray where
    a m^1.001 + a^4 v^4 / q(a) - q(a) = 0 (m, v the trial's), to 1e-6. That is f along the ray
    with a in place of a^1.001, which is at most 0.1 % |ln a| apart and never larger, so the
    point lies on or just inside the surface, and the bisection needs one power, not one per
    halving."""
    mp, v4 = mt**1.001, vt**4
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        q = (1.0 - mid * nt) * (1.0 + mid * nt)
        if q <= 0.0 or mid * mp + mid**4 * v4 / q - q > 0.0:
            hi = mid
        else:
            lo = mid
        if hi - lo < 1e-6:
            break
    return lo


@njit(cache=True, inline="always")
def _corner_holds(mt, cm, dl, free_m, released):
    """Whether a point found with m held at 0 is the closest one: m^1.001 has slope 1.001
    m^0.001, so the closest point's m solves m + cm dl 1.001 m^0.001 = mt, which is below
    1e-13 (0.97^1000) while mt < 0.97 (1.001 cm dl); above, m is let go once."""
    return free_m or released or mt == 0.0 or mt < 0.97 * 1.001 * cm * dl


@njit(cache=True, inline="always")
def _released_m(mt, cm, dl):
    """A start for m let go from the corner: its residual's root with the slope taken as 1.001."""
    return max(mt - 1.001 * cm * dl, 1e-3 * mt)


@njit(cache=True)
def _project(nt, vt, mt, cn, cv, cm):
    """Closest point on f = 0 to the trial (nt, vt, mt) in the metric diag(1/cn, 1/cv, 1/cm):
    x = x_t - dl C grad f(x). Newton on (n, v, m, dl); falls back to the radial return.
    Returns (n, v, m, converged)."""
    if vt == 0.0 and mt == 0.0:
        # pure normal force: the radial return is the closest point
        return _radial(nt, vt, mt) * nt, 0.0, 0.0, True
    a = _radial_start(nt, vt, mt)  # a start for Newton; the fallback below goes to roundoff
    n, v, m, dl = a * nt, a * vt, a * mt, 0.0
    free_v = vt > 0.0
    free_m = mt > 0.0
    released = False
    for _ in range(60):
        q = (1.0 - n) * (1.0 + n)
        if q <= 0.0 or v < 0.0 or m < 0.0:
            break
        # (m^0.001 once: m^1.001 = m m^0.001 and m^-0.999 = m^0.001 / m)
        pm = m**0.001 if m > 0.0 else 0.0
        v4 = v**4
        fn = 2.0 * n + 2.0 * n * v4 / (q * q)
        fv = 4.0 * v**3 / q
        fm = 1.001 * pm
        fnn = 2.0 + 2.0 * v4 / (q * q) + 8.0 * n * n * v4 / q**3
        fnv = 8.0 * n * v**3 / (q * q)
        fvv = 12.0 * v * v / q
        fmm = 1.001 * 0.001 * pm / m if m > 0.0 else 0.0
        r0 = n - nt + cn * dl * fn
        r1 = v - vt + cv * dl * fv if free_v else v
        r2 = m - mt + cm * dl * fm if free_m else m
        r3 = m * pm + v4 / q - q  # f(n, v, m), q > 0 here
        if (
            abs(r3) < 1e-12
            and abs(r0) < 1e-14 + 1e-12 * abs(nt)
            and abs(r1) < 1e-14 + 1e-12 * vt
            and abs(r2) < 1e-14 + 1e-12 * mt
        ):
            if _corner_holds(mt, cm, dl, free_m, released):
                return n, v, m, True
            free_m, released, m = True, True, _released_m(mt, cm, dl)
            continue
        # Newton step on [[A, c], [g^T, 0]] (A: the (n, v) block and the m diagonal) by the
        # Schur complement on dl, in scalars (no allocation in the inner loop of the kernel)
        a00 = 1.0 + cn * dl * fnn
        a01 = cn * dl * fnv
        c0 = cn * fn
        if free_v:
            a10, a11, c1 = cv * dl * fnv, 1.0 + cv * dl * fvv, cv * fv
        else:
            a10, a11, c1 = 0.0, 1.0, 0.0
        if free_m:
            a22, c2 = 1.0 + cm * dl * fmm, cm * fm
        else:
            a22, c2 = 1.0, 0.0
        det = a00 * a11 - a01 * a10
        if det == 0.0:
            break  # singular: take the radial return
        yn = (-r0 * a11 + r1 * a01) / det
        yv = (-r1 * a00 + r0 * a10) / det
        zn = (c0 * a11 - c1 * a01) / det
        zv = (c1 * a00 - c0 * a10) / det
        ym = -r2 / a22
        zm = c2 / a22
        gz = fn * zn + fv * zv + fm * zm
        if gz == 0.0:
            break
        ddl = (fn * yn + fv * yv + fm * ym + r3) / gz
        dx0, dx1, dx2 = yn - zn * ddl, yv - zv * ddl, ym - zm * ddl
        if free_m and m + dx2 < 0.0:
            # f grows like |m| near m = 0 (exponent 1.001): the closest point has m = 0
            # (a corner, as in a Tresca return); continue with m held there
            free_m = False
            m = 0.0
            continue
        # damped step: stay inside the domain of f (|n| < 1, v >= 0, m >= 0)
        step = 1.0
        for _ in range(40):
            if abs(n + step * dx0) < 1.0 and v + step * dx1 >= 0.0 and m + step * dx2 >= 0.0:
                break
            step *= 0.5
        n1, v1, m1 = n + step * dx0, v + step * dx1, m + step * dx2
        if (
            abs(r3) < 1e-12
            and abs(n1 - n) <= 1e-15 * abs(n)
            and abs(v1 - v) <= 1e-15 * v
            and abs(m1 - m) <= 1e-15 * m
        ):
            # the step no longer moves the point: converged to roundoff (near the tips |n| = 1
            # the residuals of the forces cannot reach their tolerance, as q = 1 - n^2 has
            # only the few digits of n that differ from 1)
            if _corner_holds(mt, cm, dl, free_m, released):
                return n1, v1, m1, True
            free_m, released, m1 = True, True, _released_m(mt, cm, dl)
        n, v, m = n1, v1, m1
        dl += step * ddl
    a = _radial(nt, vt, mt)
    return a * nt, a * vt, a * mt, False


@njit(cache=True, inline="always")
def _trial(p, s, dun, dus0, dus1, dus2, dth0, dth1, dth2):
    """The elastic trial in effective forces (N, V, M̆ = M / R̄; M̆ grows by k_b0 dth / R̄) and
    the strengths N̄ (tension or compression, by the trial's sign), V̄ and M̄ (N)."""
    ks, kb_rb = p[P_KS], p[P_KB_RB]
    Nt = s[S_N] + p[P_KN] * dun
    Vt0 = s[S_V0] + ks * dus0
    Vt1 = s[S_V1] + ks * dus1
    Vt2 = s[S_V2] + ks * dus2
    Mt0 = s[S_M0] + kb_rb * dth0
    Mt1 = s[S_M1] + kb_rb * dth1
    Mt2 = s[S_M2] + kb_rb * dth2
    Nb = (p[P_ST] if Nt >= 0.0 else p[P_SC]) * p[P_A]
    # M̄ = sigma_t I / R̄^2
    return (
        Nt,
        Vt0,
        Vt1,
        Vt2,
        Mt0,
        Mt1,
        Mt2,
        Nb,
        p[P_C] * p[P_A],
        0.25 * p[P_ST] * p[P_A],
    )


@njit(cache=True, inline="always")
def _flow(p, s, dunp, dusp0, dusp1, dusp2, dthp0, dthp1, dthp2):
    """Book a step's plastic increments (m, m, rad) in the state ``s``: the plastic
    displacements, the accumulated damage measures and D."""
    s[S_UNP] += dunp
    s[S_USP0] += dusp0
    s[S_USP1] += dusp1
    s[S_USP2] += dusp2
    s[S_THP0] += dthp0
    s[S_THP1] += dthp1
    s[S_THP2] += dthp2
    s[S_KN] += abs(dunp) / (p[P_UCT] if dunp >= 0.0 else p[P_UCC])
    s[S_KS] += math.sqrt(dusp0 * dusp0 + dusp1 * dusp1 + dusp2 * dusp2) / p[P_UCS]
    s[S_KB] += math.sqrt(dthp0 * dthp0 + dthp1 * dthp1 + dthp2 * dthp2) / p[P_THC]
    s[S_D] = 1.0 - math.exp(-(s[S_KN] + s[S_KS] + s[S_KB]))


@njit(cache=True, inline="always")
def _close_step(
    p, s, D0, Ne, Ve0, Ve1, Ve2, Me0, Me1, Me2, dun, dus0, dus1, dus2, dth0, dth1, dth2
):
    """Store the step's effective forces in ``s`` (which still holds the old ones; D0: the
    damage before the step) and return (N, V0, V1, V2, M0, M1, M2 handed on, D, dissipated J,
    stored J). The dissipation is the work of the mean of the old and new forces on the
    increments less the change of stored energy g psi (g = 0 once broken): zero for an
    elastic step, and the same trapezoid rule as the DEM ledger, so that ledger closes."""
    rb = p[P_RB]
    cn, cs, cb = p[P_CN], p[P_CS], p[P_CB]
    g0 = degradation(D0)
    N0, V0o, V1o, V2o = g0 * s[S_N], g0 * s[S_V0], g0 * s[S_V1], g0 * s[S_V2]
    M0o, M1o, M2o = g0 * s[S_M0], g0 * s[S_M1], g0 * s[S_M2]
    E0 = (
        0.5
        * g0
        * (
            s[S_N] ** 2 * cn
            + (s[S_V0] ** 2 + s[S_V1] ** 2 + s[S_V2] ** 2) * cs
            + (s[S_M0] ** 2 + s[S_M1] ** 2 + s[S_M2] ** 2) * cb
        )
    )
    s[S_N], s[S_V0], s[S_V1], s[S_V2], s[S_M0], s[S_M1], s[S_M2] = Ne, Ve0, Ve1, Ve2, Me0, Me1, Me2
    D = s[S_D]
    # undamaged
    psi = 0.5 * (Ne**2 * cn + (Ve0**2 + Ve1**2 + Ve2**2) * cs + (Me0**2 + Me1**2 + Me2**2) * cb)
    g = degradation(D)
    work = 0.5 * (
        (N0 + g * Ne) * dun
        + (V0o + g * Ve0) * dus0
        + (V1o + g * Ve1) * dus1
        + (V2o + g * Ve2) * dus2
        + ((M0o + g * Me0) * dth0 + (M1o + g * Me1) * dth1 + (M2o + g * Me2) * dth2) * rb
    )
    diss = work - (g * psi - E0)
    return (
        g * Ne,
        g * Ve0,
        g * Ve1,
        g * Ve2,
        g * Me0 * rb,
        g * Me1 * rb,
        g * Me2 * rb,
        D,
        diss,
        g * psi,
    )


@njit(cache=True, inline="always")
def bond_update(p, s, dun, dus0, dus1, dus2, dth0, dth1, dth2):
    """Advance one bond by the kinematic increments (elongation dun, shear dus, bending
    rotation dth; m, m, rad; the vectors in the contact plane). Updates the state ``s`` in
    place and returns (N, V0, V1, V2, M0, M1, M2, D, f after the return (an elastic step: an
    upper bound below 0), dissipated energy J, converged, stored energy J): forces in N
    (N > 0 tension), bending moment in N m. A broken bond (D > 0.99) returns zeros and
    stays broken."""
    if s[S_D] > D_BREAK:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, s[S_D], -1.0, 0.0, True, 0.0
    D0 = s[S_D]
    kn, ks, kbr = p[P_KN], p[P_KS], 0.25 * p[P_KN]  # N/m; kbr = kb / R̄^2: M̆ per (R̄ theta)
    rb = p[P_RB]
    Nt, Vt0, Vt1, Vt2, Mt0, Mt1, Mt2, Nb, Vb, Mb = _trial(
        p, s, dun, dus0, dus1, dus2, dth0, dth1, dth2
    )
    nt = Nt * (p[P_INT] if Nt >= 0.0 else p[P_INC])
    vt2 = Vt0 * Vt0 + Vt1 * Vt1 + Vt2 * Vt2
    mt2 = Mt0 * Mt0 + Mt1 * Mt1 + Mt2 * Mt2
    converged = True
    # m^1.001 <= m for m <= 1: a trial with m in place of m^1.001 inside is elastic, and the
    # power (a log and an exp) is not needed. Times q = 1 - n^2 > 0 that bound is
    # f q <= m q - a, a = q^2 - v^4, below 0 when a > 0 and m^2 q^2 < a^2 (so m < q <= 1):
    # the test needs no root of v^2 nor of m^2, and divides by nothing
    q = (1.0 - nt) * (1.0 + nt)
    v2 = vt2 * (p[P_IV] * p[P_IV])
    a = q * q - v2 * v2
    mq2 = mt2 * (p[P_IM] * p[P_IM]) * (q * q)
    if q > 0.0 and a > 0.0 and mq2 < a * a:
        # the reported f: m q <= (m^2 q^2 / a + a) / 2 bounds f q, hence f (q <= 1), and as
        # 0 < a <= 1 so does (m^2 q^2 - a^2) / 2 (< 0), which divides by nothing
        fval = 0.5 * (mq2 - a * a)
    else:
        mt = math.sqrt(mt2) * p[P_IM]
        vt = math.sqrt(vt2) * p[P_IV]
        fval = _f(nt, vt, mt)
    if fval > 0.0:
        n, v, m, converged = _project(nt, vt, mt, kn / (Nb * Nb), ks / (Vb * Vb), kbr / (Mb * Mb))
        Ne = n * Nb
        sv = v / vt if vt > 0.0 else 0.0
        sm = m / mt if mt > 0.0 else 0.0
        Ve0, Ve1, Ve2, Me0, Me1, Me2 = sv * Vt0, sv * Vt1, sv * Vt2, sm * Mt0, sm * Mt1, sm * Mt2
        # plastic increments from the force the return took away
        cth = rb / p[P_KB]
        _flow(
            p,
            s,
            (Nt - Ne) / kn,
            (Vt0 - Ve0) / ks,
            (Vt1 - Ve1) / ks,
            (Vt2 - Ve2) / ks,
            (Mt0 - Me0) * cth,
            (Mt1 - Me1) * cth,
            (Mt2 - Me2) * cth,
        )
        fval = _f(
            Ne / Nb,
            math.sqrt(Ve0 * Ve0 + Ve1 * Ve1 + Ve2 * Ve2) / Vb,
            math.sqrt(Me0 * Me0 + Me1 * Me1 + Me2 * Me2) / Mb,
        )
    else:
        # elastic: the trapezoid work equals the change of stored energy exactly (D is
        # unchanged), so nothing is dissipated and the sums are not needed
        s[S_N], s[S_V0], s[S_V1], s[S_V2], s[S_M0], s[S_M1], s[S_M2] = (
            Nt,
            Vt0,
            Vt1,
            Vt2,
            Mt0,
            Mt1,
            Mt2,
        )
        g = degradation(D0)
        psi = 0.5 * (
            Nt * Nt * p[P_CN]
            + (Vt0 * Vt0 + Vt1 * Vt1 + Vt2 * Vt2) * p[P_CS]
            + (Mt0 * Mt0 + Mt1 * Mt1 + Mt2 * Mt2) * p[P_CB]
        )
        return (
            g * Nt,
            g * Vt0,
            g * Vt1,
            g * Vt2,
            g * Mt0 * rb,
            g * Mt1 * rb,
            g * Mt2 * rb,
            D0,
            fval,
            0.0,
            True,
            g * psi,
        )
    N, V0, V1, V2, M0, M1, M2, D, diss, stored = _close_step(
        p, s, D0, Ne, Ve0, Ve1, Ve2, Me0, Me1, Me2, dun, dus0, dus1, dus2, dth0, dth1, dth2
    )
    return N, V0, V1, V2, M0, M1, M2, D, fval, diss, converged, stored


@njit(cache=True)
def _f_held(n, v, m):
    """f, finite beyond the normal strength: there its shear term takes |n| = 0.999999 (the
    authors' forces can stay outside the surface)."""
    if abs(n) < 0.999999:
        return _f(n, v, m)
    return m**1.001 + n * n + v**4 / (1.0 - 0.999999**2) - 1.0


@njit(cache=True)
def bond_update_authors(p, s, dun, dus0, dus1, dus2, dth0, dth1, dth2):
    """``bond_update`` with the plastic update of the authors' PFC model (Zheng's public
    ContactModelDBondrotation, read, not ported), the same arguments, state and returns:

    - the flow direction is the gradient of f at the trial forces (their closest-point search
      restarts from the trial point at every iteration, so it never leaves it), with n held
      inside |n| <= 0.999999 where the trial lies beyond the normal strength (there f's
      shear term takes that n too);
    - one multiplier from the consistency condition linearised at the trial point, damage's
      softening of the forces included (their denominator); a negative one gives no flow
      (they reuse the previous step's);
    - plastic flow per component only while that component is loading (normal: an increment
      in the direction of N; shear and bending: an increment that makes the trial force's
      magnitude grow), each capped at that component's whole increment in the step, so the
      forces can stay outside the surface after the return;
    - the bending plastic rotation is dlambda df/dM̃ (M̃ = M / R̄, in N), without the 1 / R̄
      that would make it work-conjugate to the rotation: the result depends on the length
      unit (tests/dem/test_bond_damage.py shows it), which closest-point does not.

    Damage, strengths, the break and the energy books are the closest-point update's."""
    if s[S_D] > D_BREAK:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, s[S_D], -1.0, 0.0, True, 0.0
    D0 = s[S_D]
    rb = p[P_RB]
    kn, ks = p[P_KN], p[P_KS]
    V_old = math.sqrt(s[S_V0] ** 2 + s[S_V1] ** 2 + s[S_V2] ** 2)
    M_old = math.sqrt(s[S_M0] ** 2 + s[S_M1] ** 2 + s[S_M2] ** 2)
    Nt, Vt0, Vt1, Vt2, Mt0, Mt1, Mt2, Nb, Vb, Mb = _trial(
        p, s, dun, dus0, dus1, dus2, dth0, dth1, dth2
    )
    Vt = math.sqrt(Vt0 * Vt0 + Vt1 * Vt1 + Vt2 * Vt2)
    Mt = math.sqrt(Mt0 * Mt0 + Mt1 * Mt1 + Mt2 * Mt2)
    fval = _f(Nt / Nb, Vt / Vb, Mt / Mb)
    Ne, Ve0, Ve1, Ve2, Me0, Me1, Me2 = Nt, Vt0, Vt1, Vt2, Mt0, Mt1, Mt2
    if fval > 0.0:
        # the effective forces are the undamaged ones; in the authors' damaged forces f,
        # its gradient and the stiffnesses all carry g, which cancels but in the damage term
        n = max(-0.999999, min(0.999999, Nt / Nb))
        v, m = Vt / Vb, Mt / Mb
        q = 1.0 - n * n
        fn = (2.0 * n + 2.0 * n * v**4 / (q * q)) / Nb  # df/dN, 1/N
        fv = 4.0 * v**3 / q / Vb  # df/dV
        fm = 1.001 * m**0.001 / Mb if m > 0.0 else 0.0  # df/dM̃
        if not math.isfinite(fval):
            fval = _f_held(Nt / Nb, v, m)
        # damage's term: df/dD of the damaged forces (-Ne, -Ve, -M̃e) times the growth of D
        # along the flow, (1 - D) (|m_n| / u_c + m_s / u_cs + m_m / theta_c); the factors g
        # of the damaged forces cancel (the multiplier carries one, the flow its inverse)
        uc_n = p[P_UCT] if Nt >= 0.0 else p[P_UCC]
        soft = -(fn * Nt + fv * Vt + fm * Mt) * (abs(fn) / uc_n + fv / p[P_UCS] + fm / p[P_THC])
        denom = -(kn * fn * fn + ks * fv * fv + (p[P_KB] / rb) * fm * fm) + soft
        dlam = -fval / denom if denom < 0.0 else 0.0
        dlam = max(dlam, 0.0)
        dunp = 0.0
        if Nt != 0.0 and dun * Nt > 0.0:  # loading in the direction of N
            dunp = math.copysign(min(dlam * abs(fn), abs(dun)), Nt)
        dus = math.sqrt(dus0 * dus0 + dus1 * dus1 + dus2 * dus2)
        dusp = min(dlam * fv, dus) if Vt > V_old else 0.0
        dth = math.sqrt(dth0 * dth0 + dth1 * dth1 + dth2 * dth2)
        dthp = min(dlam * fm, dth) if Mt > M_old else 0.0
        Ne = Nt - kn * dunp
        sv = max(Vt - ks * dusp, 0.0) / Vt if Vt > 0.0 else 0.0
        sm = max(Mt - p[P_KB] / rb * dthp, 0.0) / Mt if Mt > 0.0 else 0.0
        Ve0, Ve1, Ve2, Me0, Me1, Me2 = sv * Vt0, sv * Vt1, sv * Vt2, sm * Mt0, sm * Mt1, sm * Mt2
        cth = rb / p[P_KB]
        _flow(
            p,
            s,
            dunp,
            (Vt0 - Ve0) / ks,
            (Vt1 - Ve1) / ks,
            (Vt2 - Ve2) / ks,
            (Mt0 - Me0) * cth,
            (Mt1 - Me1) * cth,
            (Mt2 - Me2) * cth,
        )
        Nb = (p[P_ST] if Ne >= 0.0 else p[P_SC]) * p[P_A]
        fval = _f_held(
            Ne / Nb,
            math.sqrt(Ve0 * Ve0 + Ve1 * Ve1 + Ve2 * Ve2) / Vb,
            math.sqrt(Me0 * Me0 + Me1 * Me1 + Me2 * Me2) / Mb,
        )
    N, V0, V1, V2, M0, M1, M2, D, diss, stored = _close_step(
        p, s, D0, Ne, Ve0, Ve1, Ve2, Me0, Me1, Me2, dun, dus0, dus1, dus2, dth0, dth1, dth2
    )
    return N, V0, V1, V2, M0, M1, M2, D, fval, diss, True, stored
