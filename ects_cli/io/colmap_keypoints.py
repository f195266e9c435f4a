"""The keypoints a COLMAP model writes for a Scene, and the POINT2D_IDX of each observation
(the write direction of :mod:`ects_cli.io.colmap_convert`)."""

from __future__ import annotations

import numpy as np

from ..csr import offsets_from_lengths
from ..scene import Scene


def image_keypoints(scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Keypoints to write ((K', 2), CSR offsets (I + 1,)) and every observation's point2D_idx.

    With ``kp_offsets``: all keypoints, observations keep their ``obs_keypoint`` (the
    observed position overwrites its keypoint, so observations are authoritative); an
    observation without a usable index (-1, out of range, or a keypoint already taken by
    another track, which COLMAP cannot hold) gets a new keypoint appended to its image.
    Without: only the observed points, in observation order, index = position.
    """
    I, M = scene.num_images, scene.num_observations
    if scene.kp_offsets is not None:
        offs = np.asarray(scene.kp_offsets, dtype=np.int64)
        counts = np.diff(offs)
        kp = scene.obs_keypoint.astype(np.int64)
        usable = (kp >= 0) & (kp < counts[scene.obs_image])
        every = bool(usable.all())
        flat = offs[scene.obs_image] + kp if every else np.where(usable, offs[scene.obs_image] + kp, -1)
        used = flat if every else flat[usable]
        mark = np.zeros(scene.kp_xy.shape[0], dtype=bool)
        mark[used] = True
        if np.count_nonzero(mark) == used.size:  # no keypoint used twice
            taken = usable
        else:  # first use of each keypoint wins
            order = np.flatnonzero(usable)
            _, first = np.unique(flat[order], return_index=True)
            taken = np.zeros(M, dtype=bool)
            taken[order[first]] = True
            every = False
        f, xy = (flat, scene.obs_xy) if every else (flat[taken], scene.obs_xy[taken])
        all_kp = np.asarray(scene.kp_xy, dtype=np.float64)
        if not np.array_equal(all_kp[f], xy):  # an observation moved: it wins over its keypoint
            all_kp = all_kp.copy()
            all_kp[f] = xy
        idx = kp if every else np.where(taken, kp, -1)
        extra = np.flatnonzero(~taken)
    else:
        offs = np.zeros(I + 1, dtype=np.int64)
        counts = np.zeros(I, dtype=np.int64)
        all_kp = np.zeros((0, 2))
        idx = np.full(M, -1, dtype=np.int64)
        extra = np.arange(M)
    if not extra.size:
        return all_kp, offs, idx
    # stable by image, so each image's new keypoints follow observation order
    order = extra[np.argsort(scene.obs_image[extra], kind="stable")]
    img = scene.obs_image[order]
    n_extra = np.bincount(img, minlength=I)
    starts = np.concatenate([[0], np.cumsum(n_extra)[:-1]])
    rank = np.arange(order.size) - starts[img]
    idx[order] = counts[img] + rank
    new_offs = offsets_from_lengths(counts + n_extra)
    out = np.empty((int(new_offs[-1]), 2))
    old_img = np.repeat(np.arange(I), counts)
    out[new_offs[old_img] + (np.arange(all_kp.shape[0]) - offs[old_img])] = all_kp
    out[new_offs[img] + counts[img] + rank] = scene.obs_xy[order]
    return out, new_offs, idx


__all__ = ["image_keypoints"]
