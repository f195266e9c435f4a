"""Row operations of the exact simplex (``box.lp_minimize``) and of the certificate's
kernels, compiled inline: dot products of rows in the loops' order, and the ratio test."""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, inline="always")
def row_dot(G, i, v):
    """G[i] . v summed coordinate by coordinate from 0.0 (the loops' order and bits), in
    straight-line code for n = 3 (a point: the loop's overhead costs more than its sums)."""
    n = G.shape[1]
    if n == 3:
        return ((0.0 + G[i, 0] * v[0]) + G[i, 1] * v[1]) + G[i, 2] * v[2]
    acc = 0.0
    for k in range(n):
        acc += G[i, k] * v[k]
    return acc


@nb.njit(cache=True, inline="always")
def rows_dot(G, i, H, j):
    """G[i] . H[j] as ``row_dot``."""
    n = G.shape[1]
    if n == 3:
        return ((0.0 + G[i, 0] * H[j, 0]) + G[i, 1] * H[j, 1]) + G[i, 2] * H[j, 2]
    acc = 0.0
    for k in range(n):
        acc += G[i, k] * H[j, k]
    return acc


#: 1 + 2^-50: a product two roundings above ``bound * gd`` is above it by more than this
_PAST = 1.0 + 2.0 ** -50


@nb.njit(cache=True, inline="always")
def ratio_test(G, h, d, x, active, na, tol):
    """The step along the unit d from x and the row that blocks it (-1: none) among the
    rows out of the active set ``active[:na]``: the smallest t = max((h_i - G_i x) / g_i, 0)
    of the rows with g_i = G_i d > tol, a later row only where it is below
    ``bound = best (1 - 1e-12) - 1e-300`` (Bland: the smallest index among ties).

    Only what changes nothing is skipped: G_i x and the active set of rows that do not
    block d; the division of a row whose numerator is at least ``fl(fl(bound g_i) _PAST)``
    (>= bound g_i (1 + 5u) without underflow, so the quotient rounds to at least the float
    after bound: not below it); the rows after a step of 0 (bound < 0 <= every t)."""
    best_t = np.inf
    bound = np.inf
    enter = -1
    for i in range(G.shape[0]):
        gd = row_dot(G, i, d)
        if not gd > tol:
            continue
        is_active = False
        for p in range(na):
            if active[p] == i:
                is_active = True
                break
        if is_active:
            continue
        num = h[i] - row_dot(G, i, x)
        floor = bound * gd
        if floor >= 1e-290 and num >= floor * _PAST:
            continue
        t = num / gd
        if t < 0.0:
            t = 0.0
        if t < bound:
            best_t = t
            enter = i
            bound = best_t * (1.0 - 1e-12) - 1e-300
            if not bound > 0.0:
                break
    return best_t, enter
