"""The undistortion of the models ``camera`` computes itself (``camera.NUMPY_MODELS``),
compiled: K^-1 (x, y, 1), then Newton steps on the radius (``camera._undistort_radial``'s
arithmetic and stopping rule, so the same bits as its numpy form), in two passes over row
ranges that share the threads."""

from __future__ import annotations

import numba as nb
import numpy as np

from .threads import shared_among_threads


@nb.njit(cache=True, inline="always")
def _newton_radius(rd, ru, k1, k2):
    """One Newton step of ``_undistort_radial`` on one row: (new ru, step)."""
    r2 = ru * ru
    f = ru * (1.0 + k1 * r2 + k2 * r2 * r2) - rd
    df = 1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 * r2
    step = f / df if df > 0 else 0.0
    return ru - step, step


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _normalized_kernel(xy, cam, Kinv, k, is_np, iterations, out, rd, ru, steps, needs, r0,
                       r1):
    """The first pass of ``_normalized_compiled`` over the rows r0..r1: K^-1 (x, y, 1) of
    every numpy-model row into ``out``, and, where the camera distorts, the Newton steps of
    ``_undistort_radial`` until that row converges (its radius, the radius it reached and
    its step count into ``rd``, ``ru``, ``steps``; ``needs`` marks it). Returns the most
    steps any of these rows took."""
    total = 0
    for m in range(r0, r1):
        c = cam[m]
        if not is_np[c]:
            continue
        x, y = xy[m, 0], xy[m, 1]
        # numpy's einsum sums the three products in this order (checked bitwise)
        out[m, 0] = (Kinv[c, 0, 0] * x + Kinv[c, 0, 2]) + Kinv[c, 0, 1] * y
        out[m, 1] = (Kinv[c, 1, 0] * x + Kinv[c, 1, 2]) + Kinv[c, 1, 1] * y
        if k[c, 0] == 0.0 and k[c, 1] == 0.0:
            continue
        needs[m] = True
        rd[m] = np.hypot(out[m, 0], out[m, 1])
        r = rd[m]
        n = iterations
        for it in range(iterations):
            r, step = _newton_radius(rd[m], r, k[c, 0], k[c, 1])
            if abs(step) <= 1e-15 * max(r, 1.0):
                n = it + 1
                break
        ru[m] = r
        steps[m] = n
        if n > total:
            total = n
    return total


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _normalized_finish(cam, k, out, rd, ru, steps, needs, total, r0, r1):
    """The second pass over the rows r0..r1: each distorted row continues to ``total``
    Newton steps (the call's most), then is scaled to its undistorted radius, or NaN where
    the model cannot be inverted there."""
    for m in range(r0, r1):
        if not needs[m]:
            continue
        c = cam[m]
        k1, k2 = k[c, 0], k[c, 1]
        r = ru[m]
        for _ in range(total - steps[m]):
            r, step = _newton_radius(rd[m], r, k1, k2)
            if step == 0.0:
                break  # r is a fixed point: every later step is 0 and leaves it as it is
        r2 = r * r
        resid = abs(r * (1.0 + k1 * r2 + k2 * r2 * r2) - rd[m])
        df = 1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 * r2
        if df <= 0 or resid > 1e-10 * max(rd[m], 1.0) or r < 0:
            out[m, 0] = np.nan
            out[m, 1] = np.nan
            continue
        scale = r / rd[m] if rd[m] > 0 else 1.0
        out[m, 0] *= scale
        out[m, 1] *= scale


#: rows from which ``_normalized_compiled`` shares its passes among the threads; fewer
#: (the short last block of a large call, a kernel group's warm-up) take one pass here
SPLIT_FROM = 1 << 14


def _normalized_compiled(xy, cam, Kinv, k, is_np, iterations):
    """The numpy-model rows of ``_normalized``, compiled: ``_undistort_radial``'s very
    arithmetic and its stopping rule (every distorted row of the call takes the same number
    of Newton steps, the first at which all of them are converged), so the result is the
    numpy form's to the bit. Two passes over row ranges on the threads
    (``threads.shared_among_threads``): each row's steps to its own convergence, then, once
    the call's most is known, every row on to it; the ranges change no bit."""
    B = xy.shape[0]
    out = np.full((B, 2), np.nan)
    rd, ru = np.zeros(B), np.zeros(B)
    steps = np.zeros(B, dtype=np.int64)
    needs = np.zeros(B, dtype=np.bool_)
    parts = nb.get_num_threads() if B >= SPLIT_FROM else 1
    cuts = [B * j // parts for j in range(parts + 1)]
    most = max(shared_among_threads(parts, lambda j: _normalized_kernel(
        xy, cam, Kinv, k, is_np, iterations, out, rd, ru, steps, needs, cuts[j],
        cuts[j + 1])))
    shared_among_threads(parts, lambda j: _normalized_finish(
        cam, k, out, rd, ru, steps, needs, most, cuts[j], cuts[j + 1]))
    return out
