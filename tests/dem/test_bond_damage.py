"""One soft-rock bond (femdem/dem/softrock/bond.py) on prescribed kinematic paths: the
elastic stiffnesses, the four pure strengths, the return onto the yield surface on mixed
paths, damage that never decreases, non-negative dissipation equal to the area under the
force-displacement curve, and a broken bond that stays broken."""

import math

import numpy as np
import pytest

from femdem.dem.softrock.bond import (
    P_A,
    P_I,
    P_KB,
    P_KN,
    P_KS,
    P_RB,
    bond_params,
    bond_update,
    bond_update_authors,
    new_state,
)

R = 50e-6  # m, grain radius (d00-scale grains)
UC = 0.061 * 100e-6  # m, softening length
ST, SC, C = 4.0e6, 22.0e6, 4.5e6  # Pa, Maastricht calcarenite (docs/theory.md)
P = bond_params(R, R, 2.5e9, 2.4, ST, SC, C, UC, 0.04)


def in_plane(update):
    """``update`` with the contact plane as the x-y plane, as the tests below state their paths:
    increments (dun, dus0, dus1, dth0, dth1), returns (N, V0, V1, M0, M1, D, f, dissipated,
    converged, stored)."""

    def step(p, s, dun, dus0, dus1, dth0, dth1):
        r = update(p, s, dun, dus0, dus1, 0.0, dth0, dth1, 0.0)
        return r[0], r[1], r[2], r[4], r[5], *r[7:]

    return step


cp_step, au_step = in_plane(bond_update), in_plane(bond_update_authors)


def run(direction, total, steps, p=P, update=cp_step):
    """Apply ``total`` x direction (dun, dus0, dus1, dth0, dth1) in equal steps; the records
    (N, V0, V1, M0, M1, D, f, dissipated) of each step, stopping once the bond breaks."""
    s = new_state()
    inc = np.asarray(direction, float) * total / steps
    out = []
    for _ in range(steps):
        r = update(p, s, *inc)
        out.append(r[:8])
        if r[5] > 0.99:
            break
    return np.array(out), s


def test_geometry_follows_the_parallel_bond():
    rb = min(R, 0.7 * R)
    p = bond_params(R, 0.7 * R, 2.5e9, 2.4, ST, SC, C, UC, 0.04)
    kn = 2.5e9 / (1.7 * R)
    assert (
        p[P_RB] == rb
        and p[P_A] == pytest.approx(math.pi * rb**2)
        and p[P_I] == pytest.approx(math.pi * rb**4 / 4)
    )
    assert p[P_KN] == pytest.approx(kn * p[P_A]) and p[P_KS] == pytest.approx(kn / 2.4 * p[P_A])
    assert p[P_KB] == pytest.approx(kn * p[P_I])


def test_elastic_response_is_the_stiffness_exactly():
    s = new_state()
    d = np.array([1e-9, 2e-10, -1e-10, 1e-6, -2e-6])
    N, V0, V1, M0, M1, D, f, diss, _, _ = cp_step(P, s, *d)
    assert D == 0.0 and f < 0 and abs(diss) < 1e-12 * abs(N * d[0])
    assert N == pytest.approx(P[P_KN] * d[0], rel=1e-14)
    assert (V0, V1) == pytest.approx((P[P_KS] * d[1], P[P_KS] * d[2]), rel=1e-14)
    assert (M0, M1) == pytest.approx((P[P_KB] * d[3], P[P_KB] * d[4]), rel=1e-14)


@pytest.mark.parametrize(
    "mode,direction,column,strength",
    [
        ("tension", [1, 0, 0, 0, 0], 0, ST * P[P_A]),
        ("compression", [-1, 0, 0, 0, 0], 0, SC * P[P_A]),
        ("shear", [0, 0.6, 0.8, 0, 0], None, C * P[P_A]),
        ("bending", [0, 0, 0, 0.8, -0.6], "m", ST * P[P_I] / P[P_RB]),
    ],
)
def test_pure_paths_yield_at_their_strength(mode, direction, column, strength):
    """The largest force on a monotonic path is the strength (the first plastic step already
    softens by 1 - D, so the peak sits a step's damage below it), every state after a
    return is on or inside the surface, and D never decreases."""
    arr, _ = run(direction, 6 * UC if mode != "bending" else 0.4, 40000)
    if column is None:
        force = np.hypot(arr[:, 1], arr[:, 2])
    elif column == "m":
        force = np.hypot(arr[:, 3], arr[:, 4])
    else:
        force = np.abs(arr[:, column])
    assert force.max() == pytest.approx(strength, rel=2e-4)
    assert force.max() <= strength * (1 + 1e-12)
    assert np.all(arr[:, 6] <= 1e-8)
    assert np.all(np.diff(arr[:, 5]) >= 0.0)
    assert arr[-1, 5] > 0.99  # it breaks


@pytest.mark.parametrize("refine", [20, 400], ids=["coarse", "fine"])
def test_mixed_paths_end_on_the_surface_and_dissipate(refine):
    """Random mixed paths: f <= 1e-8 after every return, D never decreases, the dissipated
    energy (trapezoid work less the change of stored energy) never falls below zero. With
    increments smaller than the elastic range (fine: u_c/400 = 0.015 um against 0.16 um)
    no step dissipates a negative amount; with coarse ones (u_c/20) a step that crosses the
    whole elastic range can, by the trapezoid rule, but the running total stays >= 0."""
    rng = np.random.default_rng(7)
    scale = np.array([UC, UC, UC, 0.04, 0.04]) / refine
    for _ in range(5):
        s = new_state()
        D_prev = 0.0
        total = 0.0
        for _step in range(400 * refine // 20):
            d = rng.normal(size=5) * scale + np.array([0.3, 0.2, 0.0, 0.1, 0.0]) * scale
            N, V0, V1, M0, M1, D, f, diss, _, _ = cp_step(P, s, *d)
            assert f <= 1e-8
            assert D >= D_prev
            e_scale = (ST * P[P_A]) * np.abs(d[:3]).sum() + ST * P[P_I] / P[P_RB] * np.abs(
                d[3:]
            ).sum()
            total += diss
            assert total >= -1e-9 * e_scale
            if refine > 20:
                assert diss >= -1e-9 * e_scale
            D_prev = D
            if D > 0.99:
                break


def test_tension_softening_dissipates_the_area_under_the_curve():
    """Monotonic tension to failure: the dissipated energy equals the area under N(u_n) to
    1 %, and both match the closed form: elastic loading to N̄ = sigma_t A, then, on the
    surface (the effective force stays at N̄), N = N̄ g(D) with D = 1 - exp(-u_p / u_c): 1 - D
    up to D = 0.98, then fading linearly to 0 at D = 0.99. Energy released per unit damage
    is N̄ u_c g(D) / (1 - D): over 0..0.98 that gives 0.98 N̄ u_c, over the fade
    2 int (0.99 - D) / (1 - D) dD = 0.02 (1 - ln 2) N̄ u_c."""
    arr, _ = run([1, 0, 0, 0, 0], 6 * UC, 60000)
    du = 6 * UC / 60000
    N = np.concatenate([[0.0], arr[:, 0]])
    area = float(np.sum(0.5 * (N[1:] + N[:-1]) * du))
    diss = float(arr[:, 7].sum())
    Nb = ST * P[P_A]
    closed = 0.5 * Nb**2 / P[P_KN] + Nb * UC * (0.98 + 0.02 * (1 - math.log(2.0)))
    assert diss == pytest.approx(area, rel=0.01)
    assert diss == pytest.approx(closed, rel=0.01)


@pytest.mark.parametrize(
    "direction",
    [[1, 0, 0, 0, 0], [0, 1, 0, 0, 0], [0, 0, 0, 0, 1], [-1, 0, 0, 0, 0]],
    ids=["tension", "shear", "bending", "compression"],
)
def test_force_is_continuous_at_the_break(direction):
    """Softening to failure with steps refined near the break: the force handed on in the
    breaking step differs from the step before by less than 1e-6 of the peak force (it
    fades to zero with D instead of dropping the last 1 % of the effective force)."""
    s = new_state()
    inc = np.asarray(direction, float)
    scale = UC if direction[3] == 0 and direction[4] == 0 else 0.04
    prev, peak, step = None, 0.0, 1e-3
    for _ in range(200000):
        r = cp_step(P, s, *(inc * scale * step))
        F = np.array(r[:5])
        mag = float(np.abs(F).max())
        peak = max(peak, mag)
        if r[5] > 0.99:
            assert float(np.abs(F - prev).max()) <= 1e-6 * peak
            assert mag == 0.0
            return
        if r[5] > 0.985:
            step = 1e-5  # resolve the approach to the break
        prev = F
    raise AssertionError("the bond did not break")


def test_a_broken_bond_stays_broken():
    arr, s = run([1, 0, 0, 0, 0], 6 * UC, 20000)
    assert arr[-1, 5] > 0.99 and arr[-1, 0] == 0.0
    r = cp_step(P, s, -1e-6, 0.0, 0.0, 0.0, 0.0)
    assert r[:5] == (0.0, 0.0, 0.0, 0.0, 0.0)


# ----------------------------------------------------------------------------- the authors' rule
def run_with(update, direction, total, steps, p=P):
    return run(direction, total, steps, p, update)[0]


def force_and_moment(a):
    return np.sqrt(a[:, 0] ** 2 + a[:, 1] ** 2 + a[:, 2] ** 2), np.hypot(a[:, 3], a[:, 4])


@pytest.mark.parametrize(
    "direction,total",
    [
        ([1, 0, 0, 0, 0], 6 * UC),
        ([-1, 0, 0, 0, 0], 6 * UC),
        ([0, 0.6, 0.8, 0, 0], 6 * UC),
        ([0, 0, 0, 0.8, -0.6], 0.4),
    ],
    ids=["tension", "compression", "shear", "bending"],
)
def test_the_authors_rule_equals_closest_point_on_pure_paths(direction, total):
    """On one component the two rules flow alike: the same peak (to 1e-3: the authors' force
    stays a step's overshoot outside the surface), fracture energy (to 1e-3) and step of the
    break (to 0.1 %)."""
    cp = run_with(cp_step, direction, total, 20000)
    au = run_with(au_step, direction, total, 20000)
    (Fc, Mc), (Fa, Ma) = force_and_moment(cp), force_and_moment(au)
    peak_c, peak_a = max(Fc.max(), Mc.max()), max(Fa.max(), Ma.max())
    assert peak_a == pytest.approx(peak_c, rel=1e-3)
    assert au[:, 7].sum() == pytest.approx(cp[:, 7].sum(), rel=1e-3)
    assert len(au) == pytest.approx(len(cp), rel=1e-3) and au[-1, 5] > 0.99


def test_the_authors_caps_lower_the_peak_in_compression_with_shear():
    """Compression with shear (equal increments) on two 50 um grains: each component's
    plastic flow capped at its own increment lowers the peak force from closest-point's
    134 mN to 89 mN (measured; the issue's reading of their code: 122 against ~80 mN), and
    the force stays outside the surface after a return (f up to 0.14)."""
    cp = run_with(cp_step, [-1, 1, 0, 0, 0], 6 * UC, 20000)
    au = run_with(au_step, [-1, 1, 0, 0, 0], 6 * UC, 20000)
    peak_c, peak_a = force_and_moment(cp)[0].max(), force_and_moment(au)[0].max()
    assert peak_c == pytest.approx(0.1343, rel=0.01) and peak_a == pytest.approx(0.0894, rel=0.01)
    assert np.all(cp[:, 6] <= 1e-8) and au[:, 6].max() > 0.05
    assert np.all(np.diff(au[:, 5]) >= 0.0) and au[:, 7].sum() > 0


def test_the_authors_plastic_increments_are_capped_and_only_on_loading_components():
    """A step that loads shear hard and unloads the normal force: no normal plastic flow, and
    the shear plastic displacement grows by no more than the shear increment."""
    from femdem.dem.softrock.bond import S_UNP, S_USP0, S_USP1

    s = new_state()
    for _ in range(400):
        au_step(P, s, 1e-10, 2e-9, 0.0, 0.0, 0.0)  # tension with shear, into yield
    assert s[S_UNP] > 0
    unp, usp = s[S_UNP], np.hypot(s[S_USP0], s[S_USP1])
    du = 5e-8
    au_step(P, s, -1e-10, du, 0.0, 0.0, 0.0)  # normal unloading, shear loading
    assert s[S_UNP] == unp
    assert 0 < np.hypot(s[S_USP0], s[S_USP1]) - usp <= du * (1 + 1e-12)


def in_mm(p_si):
    """The same bond with lengths in mm (forces in N, stresses in N/mm^2, moments in N mm)."""
    return bond_params(
        R * 1e3, R * 1e3, 2.5e9 * 1e-6, 2.4, ST * 1e-6, SC * 1e-6, C * 1e-6, UC * 1e3, 0.04
    )


@pytest.mark.parametrize(
    "update,same", [(cp_step, True), (au_step, False)], ids=["closest-point", "authors"]
)
def test_only_the_authors_rule_depends_on_the_length_unit(update, same):
    """Shear with bending, once in m and once in mm: closest-point gives the same forces in N
    (to 1e-9); the authors' bending flow dlambda df/dM̃ lacks the 1 / R̄ that makes it
    work-conjugate to the rotation, so its forces change with the unit (measured: by up to
    23 % of the peak along the path, peaks 26.70 against 26.74 mN)."""
    d = np.array([0.0, 1.0, 0.0, 0.04 / UC, 0.0])
    a = run_with(update, d, 3 * UC, 4000)
    b = run_with(update, d * np.array([1e3, 1e3, 1e3, 1, 1]), 3 * UC, 4000, p=in_mm(P))
    n = min(len(a), len(b))
    Fa, Fb = force_and_moment(a[:n])[0], force_and_moment(b[:n])[0]
    diff = np.abs(Fa - Fb).max() / Fa.max()
    if same:
        assert diff < 1e-9
    else:
        assert diff > 0.01


@pytest.mark.parametrize(
    "update", [bond_update, bond_update_authors], ids=["closest-point", "authors"]
)
def test_the_update_turns_with_its_plane(update):
    """A mixed path into damage, once in the x-y plane and once turned into another plane
    (the pair kernel hands the update global components): the same normal force, damage,
    f and dissipation, and the shear force and moment turned by the same rotation (1e-12)."""
    rng = np.random.default_rng(5)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    scale = np.array([UC, UC, UC, 0.04, 0.04]) / 50
    s_flat, s_turned = new_state(), new_state()
    for _ in range(300):
        d = rng.normal(size=5) * scale + np.array([0.3, 0.2, 0.0, 0.1, 0.0]) * scale
        us, th = np.array([d[1], d[2], 0.0]), np.array([d[3], d[4], 0.0])
        a = update(P, s_flat, d[0], *us, *th)
        b = update(P, s_turned, d[0], *(Q @ us), *(Q @ th))
        force = max(abs(a[0]), np.abs(a[1:4]).max(), 1e-30)
        moment = max(np.abs(a[4:7]).max(), 1e-30)
        assert b[0] == pytest.approx(a[0], rel=1e-12, abs=1e-12 * force)
        assert np.allclose(b[1:4], Q @ np.array(a[1:4]), rtol=0, atol=1e-12 * force)
        assert np.allclose(b[4:7], Q @ np.array(a[4:7]), rtol=0, atol=1e-12 * moment)
        assert b[7] == pytest.approx(a[7], rel=1e-12, abs=1e-15)
        # (relative too: once the bond is spent its forces are nil but its dissipation is not)
        assert b[9] == pytest.approx(a[9], rel=1e-12, abs=1e-12 * force * UC)
        if a[7] > 0.99:
            break
    assert a[7] > 0.01  # the path went into damage


def _closest_by_search(nt, vt, mt, cn, cv, cm):
    """The point of f = 0 nearest the trial in the metric diag(1/cn, 1/cv, 1/cm), by a grid
    search refined ten times over (an independent method: the surface as v = (q (q -
    m^1.001))^(1/4), q = 1 - n^2 > m^1.001, over its parameters n and m). Returns the squared
    distance."""
    lo_n, hi_n, lo_m, hi_m = -1.0, 1.0, 0.0, 1.0
    for _ in range(12):
        n = np.linspace(lo_n, hi_n, 161)[:, None]
        m = np.linspace(lo_m, hi_m, 161)[None, :]
        q = (1.0 - n) * (1.0 + n)
        room = q - m**1.001
        v = np.abs(q * room) ** 0.25
        d = np.where(
            (q > 0) & (room >= 0),
            (n - nt) ** 2 / cn + (v - vt) ** 2 / cv + (m - mt) ** 2 / cm,
            np.inf,
        )
        a, b = np.unravel_index(np.argmin(d), d.shape)
        best = d[a, b]
        wn, wm = (hi_n - lo_n) / 8, (hi_m - lo_m) / 8
        lo_n, hi_n = max(-1.0, n[a, 0] - wn), min(1.0, n[a, 0] + wn)
        lo_m, hi_m = max(0.0, m[0, b] - wm), min(1.0, m[0, b] + wm)
    return best


def test_the_return_is_the_closest_point_of_the_surface():
    """Trials outside the surface, in the bond's own metric (tension and compression), many
    near the tips |n| = 1 with little shear or with bending whose closest point has small
    m > 0: the return converges and lands no farther than the nearest point a grid search
    finds (within its resolution), and on the surface."""
    from femdem.dem.softrock.bond import _f, _project

    rng = np.random.default_rng(0)
    kn, ks, kbr = P[P_KN], P[P_KS], 0.25 * P[P_KN]
    A, done = P[P_A], 0
    while done < 120:
        nt, vt, mt = rng.uniform(-1.5, 1.5), abs(rng.normal(0, 0.7)), abs(rng.normal(0, 0.7))
        if done % 3 == 0:
            vt = abs(rng.normal(0, 0.02))
        if _f(nt, vt, mt) <= 0.0:
            continue
        Nb = (ST if nt >= 0 else SC) * A
        c = (kn / Nb**2, ks / (C * A) ** 2, kbr / (0.25 * ST * A) ** 2)
        n, v, m, converged = _project(nt, vt, mt, *c)
        d = (n - nt) ** 2 / c[0] + (v - vt) ** 2 / c[1] + (m - mt) ** 2 / c[2]
        assert converged and abs(_f(n, v, m)) < 1e-11, (nt, vt, mt)
        assert d <= _closest_by_search(nt, vt, mt, *c) * (1.0 + 1e-6), (nt, vt, mt)
        done += 1
