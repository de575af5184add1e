"""Cell binning and a half Verlet neighbour list (pairs i < j within a cutoff), in CSR form.

A pair enters the list when the surface gap is below ``reach + skin`` (reach: the contact
law's interaction range). Rows are sorted by j so that contact history can be found by
binary search when the list is rebuilt, also after particles were reordered.
"""

import numpy as np
from numba import njit, prange

from ..numba_setup import ensure_configured


def cell_grid(x, cell_size, max_cells):
    """Lower corner, cell size and cell counts of a grid covering the points ``x``."""
    lo = x.min(axis=0)
    hi = x.max(axis=0)
    span = np.maximum(hi - lo, 1e-300)
    h = float(cell_size)
    ncell = np.maximum(np.floor(span / h).astype(np.int64), 1)
    while np.prod(ncell) > max_cells:  # few particles in a large box: coarser cells
        h *= 1.26
        ncell = np.maximum(np.floor(span / h).astype(np.int64), 1)
    # cells are at least h wide, so the 27 neighbours of a cell cover the cutoff
    hcell = span / ncell
    return lo, hcell, ncell


@njit(cache=True)
def cell_keys(x, lo, hcell, ncell):
    """Linear cell index of each point (x fastest)."""
    n = x.shape[0]
    keys = np.empty(n, np.int64)
    for i in range(n):
        c0 = min(max(int((x[i, 0] - lo[0]) / hcell[0]), 0), ncell[0] - 1)
        c1 = min(max(int((x[i, 1] - lo[1]) / hcell[1]), 0), ncell[1] - 1)
        c2 = min(max(int((x[i, 2] - lo[2]) / hcell[2]), 0), ncell[2] - 1)
        keys[i] = c0 + ncell[0] * (c1 + ncell[1] * c2)
    return keys


@njit(cache=True)
def _bin(keys, ncells):
    n = keys.shape[0]
    start = np.zeros(ncells + 1, np.int64)
    for i in range(n):
        start[keys[i] + 1] += 1
    for c in range(ncells):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    items = np.empty(n, np.int32)
    for i in range(n):
        c = keys[i]
        items[fill[c]] = i
        fill[c] += 1
    return start, items


@njit(parallel=True, cache=True)
def _pairs(x, r, h, keys, start, items, ncell, extra, counts, row_start, nbr, fill):
    """Count (fill=False) or write (fill=True) the pairs i < j with gap < extra + h_i + h_j."""
    n = x.shape[0]
    nx, ny, nz = ncell[0], ncell[1], ncell[2]
    for i in prange(n):
        c = keys[i]
        cx = c % nx
        cy = (c // nx) % ny
        cz = c // (nx * ny)
        cnt = 0
        base = row_start[i] if fill else 0
        for dz in range(-1, 2):
            z = cz + dz
            if z < 0 or z >= nz:
                continue
            for dy in range(-1, 2):
                y = cy + dy
                if y < 0 or y >= ny:
                    continue
                for dx in range(-1, 2):
                    xx = cx + dx
                    if xx < 0 or xx >= nx:
                        continue
                    cc = xx + nx * (y + ny * z)
                    for q in range(start[cc], start[cc + 1]):
                        j = items[q]
                        if j <= i:
                            continue
                        d0 = x[j, 0] - x[i, 0]
                        d1 = x[j, 1] - x[i, 1]
                        d2 = x[j, 2] - x[i, 2]
                        cut = r[i] + r[j] + extra + h[i] + h[j]
                        if d0 * d0 + d1 * d1 + d2 * d2 < cut * cut:
                            if fill:
                                nbr[base + cnt] = j
                            cnt += 1
        if fill:
            # insertion sort of the row by j (rows are short)
            for a in range(base + 1, base + cnt):
                v = nbr[a]
                b = a - 1
                while b >= base and nbr[b] > v:
                    nbr[b + 1] = nbr[b]
                    b -= 1
                nbr[b + 1] = v
        else:
            counts[i] = cnt


@njit(cache=True)
def reverse_list(row_start, nbr, n, rev_k):
    """For each particle j, the list entries k whose partner is j (CSR), written to ``rev_k``."""
    rev_start = np.zeros(n + 1, np.int64)
    m = nbr.shape[0]
    for k in range(m):
        rev_start[nbr[k] + 1] += 1
    for j in range(n):
        rev_start[j + 1] += rev_start[j]
    fill = rev_start[:-1].copy()
    for i in range(n):
        for k in range(row_start[i], row_start[i + 1]):
            j = nbr[k]
            rev_k[fill[j]] = k
            fill[j] += 1
    return rev_start, rev_k


def build_list(x, r, extra, max_cells_per_particle=4, halo=None):
    """Half neighbour list of pairs with surface gap < ``extra`` (m), plus ``halo[i] +
    halo[j]`` if given (per particle, m: a reach that grows with each grain's own scale).

    Returns (row_start int64[n+1], nbr int32[m], rev_start int64[n+1], rev_k int32[m]; int64
    beyond 2**31 entries: the gather reads it every step).
    """
    ensure_configured()
    n = x.shape[0]
    h = np.zeros(n) if halo is None else np.ascontiguousarray(halo, dtype=np.float64)
    cell = 2.0 * float((r + h).max()) + float(extra)
    lo, hcell, ncell = cell_grid(x, cell, max(8, max_cells_per_particle * n))
    keys = cell_keys(x, lo, hcell, ncell)
    start, items = _bin(keys, int(np.prod(ncell)))
    counts = np.zeros(n, np.int64)
    row_start = np.zeros(n + 1, np.int64)
    dummy = np.zeros(1, np.int32)
    _pairs(x, r, h, keys, start, items, ncell, extra, counts, row_start, dummy, False)
    np.cumsum(counts, out=row_start[1:])
    nbr = np.empty(int(row_start[-1]), np.int32)
    _pairs(x, r, h, keys, start, items, ncell, extra, counts, row_start, nbr, True)
    rev_k = np.empty(nbr.size, np.int32 if nbr.size < 2**31 else np.int64)
    rev_start, rev_k = reverse_list(row_start, nbr, n, rev_k)
    return row_start, nbr, rev_start, rev_k


def cell_order(x, r, extra):
    """A permutation that sorts particles by cell (for memory locality)."""
    cell = 2.0 * float(r.max()) + float(extra)
    lo, hcell, ncell = cell_grid(x, cell, max(8, 4 * x.shape[0]))
    return np.argsort(cell_keys(x, lo, hcell, ncell), kind="stable")


@njit(cache=True, inline="always")
def _find(row_start, nbr, a, b):
    lo = row_start[a]
    hi = row_start[a + 1] - 1
    while lo <= hi:
        mid = (lo + hi) // 2
        v = nbr[mid]
        if v == b:
            return mid
        if v < b:
            lo = mid + 1
        else:
            hi = mid - 1
    return -1


@njit(parallel=True, cache=True)
def transfer_history(
    row_start, nbr, old_row_start, old_nbr, old_of_new, old_hist, old_touch, flip, hist, touch
):
    """Copy each pair's state from the old list to the new one (indices may be permuted)."""
    n = row_start.shape[0] - 1
    nh = hist.shape[1]
    for i in prange(n):
        oi = old_of_new[i]
        for k in range(row_start[i], row_start[i + 1]):
            oj = old_of_new[nbr[k]]
            if oi < oj:
                ko = _find(old_row_start, old_nbr, oi, oj)
                swapped = False
            else:
                ko = _find(old_row_start, old_nbr, oj, oi)
                swapped = True
            if ko < 0:
                touch[k] = 0
                for h in range(nh):
                    hist[k, h] = 0.0
                continue
            touch[k] = old_touch[ko]
            for h in range(nh):
                hist[k, h] = old_hist[ko, h] * (flip[h] if swapped else 1.0)
