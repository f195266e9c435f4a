"""Known-rotation structure from motion as one sparse (P0) problem.

With every camera's left 3x3 block ``M_i = K_i R_i`` known, the unknowns are the camera
translations ``t_i`` (I, 3) and the points ``X_p`` (P, 3). Observation m (image i, point p,
ideal-pinhole pixel u) has the two residuals (the paper's Eq. (1)-(2), 6 unknowns each)

    r_mj = c_mj . (R_i X_p + t_i) / (k_i3 . (R_i X_p + t_i)),   c_mj = k_ij - u_mj k_i3,

where ``k_ij`` is row j of K_i. Both numerator and depth are linear in (t_i, X_p) with no
constant term: the problem is homogeneous, so besides the translation gauge (the first
camera's t fixed) a scale has to be fixed (``Gauge``). For cameras whose K is not metric
(VGG Dinosaur) the unknown 4th column of P_i is ``p_i = K_i t_i``; solving for t_i is the
same problem under an invertible linear change of variables.

``KnownRotationSystem`` holds the observations, its per-track and per-camera (P0)
sub-problems (n = 3 each) for the batched pipeline, and the sparse linear rows used by the
linear initialisation and by Bisect-II. ``prepare_problem`` builds it from a Scene.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba as nb
import numpy as np
import scipy.sparse as sp

from ..camera import ideal_observations, intrinsic_matrices
from ..errors import ModelError
from ..scene import Scene
from ..csr import offsets_from_lengths
from .quotient import QuotientProblems


@dataclass
class Gauge:
    """The gauge of the homogeneous known-rotation problem.

    ``fixed_image``'s translation is held (at 0 after ``KnownRotationSystem.to_gauge``: its
    camera centre is the origin) and the scale is fixed by holding coordinate
    ``scale_axis`` of image ``scale_image``'s translation at its start value.
    """

    fixed_image: int = 0
    scale_image: int = 1
    scale_axis: int = 0


@dataclass
class KnownRotationSystem:
    """All observations of a known-rotation problem, CSR by track.

    Shapes: M observations, I images, P points.
    """

    AX: np.ndarray
    """(M, 2, 3) numerator rows acting on the point: ``c_mj R_i``."""
    At: np.ndarray
    """(M, 2, 3) numerator rows acting on the translation: ``c_mj``."""
    BX: np.ndarray
    """(M, 3) depth row acting on the point: ``k_i3 R_i``."""
    Bt: np.ndarray
    """(M, 3) depth row acting on the translation: ``k_i3``."""
    image: np.ndarray
    """(M,) int64 image of each observation."""
    track_offsets: np.ndarray
    """(P + 1,) int64 CSR offsets of each point's observations."""
    num_images: int
    R: np.ndarray
    """(I, 3, 3) the known world-to-camera rotations (for camera centres)."""
    _cache: dict = field(default_factory=dict, repr=False)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arrays(cls, K: np.ndarray, R: np.ndarray, uv: np.ndarray, image: np.ndarray,
                    track_offsets: np.ndarray) -> "KnownRotationSystem":
        """Build from per-image K (I, 3, 3), R (I, 3, 3) and ideal observations uv (M, 2).

        ``image`` (M,) gives each observation's image; observations are CSR by track.
        """
        image = np.ascontiguousarray(image, dtype=np.int64)
        Km = K[image]
        c = Km[:, :2, :] - uv[:, :, None] * Km[:, 2:3, :]     # (M, 2, 3)
        Rm = R[image]
        AX = np.einsum("mjk,mkl->mjl", c, Rm)
        Bt = np.ascontiguousarray(Km[:, 2, :])
        BX = np.einsum("mk,mkl->ml", Bt, Rm)
        return cls(AX=np.ascontiguousarray(AX), At=np.ascontiguousarray(c), BX=BX, Bt=Bt,
                   image=image, track_offsets=np.ascontiguousarray(track_offsets, dtype=np.int64),
                   num_images=int(R.shape[0]), R=np.asarray(R, dtype=np.float64))

    # ------------------------------------------------------------------ sizes / indices
    @property
    def num_observations(self) -> int:
        return int(self.image.shape[0])

    @property
    def num_points(self) -> int:
        return int(self.track_offsets.shape[0] - 1)

    @property
    def track(self) -> np.ndarray:
        """(M,) point of each observation."""
        if "track" not in self._cache:
            self._cache["track"] = np.repeat(np.arange(self.num_points, dtype=np.int64),
                                             np.diff(self.track_offsets))
        return self._cache["track"]

    @property
    def image_order(self) -> tuple[np.ndarray, np.ndarray]:
        """Observations sorted by image (stable) and the (I + 1,) CSR offsets by image."""
        if "image_order" not in self._cache:
            order = np.argsort(self.image, kind="stable")
            counts = np.bincount(self.image, minlength=self.num_images)
            self._cache["image_order"] = (order, np.concatenate([[0], np.cumsum(counts)]))
        return self._cache["image_order"]

    # ------------------------------------------------------------------ evaluation
    def numerators_depths(self, t: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Numerators (M, 2) and depths (M,) at t (I, 3), X (P, 3)."""
        M = self.num_observations
        num, depth = np.empty((M, 2)), np.empty(M)
        _numerators_depths_kernel(self.AX, self.At, self.BX, self.Bt, self.image, self.track,
                                  _f64(t), _f64(X), num, depth)
        return num, depth

    def residuals(self, t: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residuals r (M, 2) in ideal-image pixels and depths (M,)."""
        num, depth = self.numerators_depths(t, X)
        with np.errstate(divide="ignore", invalid="ignore"):
            return num / depth[:, None], depth

    def cost(self, t: np.ndarray, X: np.ndarray) -> float:
        """E = sum of squared residuals (the L2 objective); inf if a depth is <= 0."""
        return float(_cost_kernel(self.AX, self.At, self.BX, self.Bt, self.image, self.track,
                                  _f64(t), _f64(X)))

    def linf_coordinate(self, t: np.ndarray, X: np.ndarray) -> float:
        """max_mj |r_mj| (the quantity Bisect-II's LP bounds); inf if a depth is <= 0."""
        r, depth = self.residuals(t, X)
        if r.size == 0:
            return 0.0
        if not np.all(depth > 0):
            return float("inf")
        return float(np.abs(r).max())

    def camera_centers(self, t: np.ndarray) -> np.ndarray:
        """(I, 3) camera centres ``-R_i^T t_i``."""
        return -np.einsum("nji,nj->ni", self.R, t)

    # ------------------------------------------------------------------ gauge
    def to_gauge(self, t: np.ndarray, X: np.ndarray, fixed_image: int = 0,
                 scale: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Move the world so that ``fixed_image``'s centre is the origin (t = 0), then scale
        by ``scale`` (default 1). Residuals are unchanged (the problem is homogeneous)."""
        C0 = self.camera_centers(t)[fixed_image]
        Xn = X - C0
        tn = t + np.einsum("nij,j->ni", self.R, C0)
        tn[fixed_image] = 0.0
        s = 1.0 if scale is None else float(scale)
        return tn * s, Xn * s

    def default_gauge(self, t: np.ndarray, fixed_image: int = 0) -> Gauge:
        """The scale coordinate: the largest |t_i[k]| of the start (far from zero, so that
        holding it fixes the scale without pinning the solution near a degenerate value)."""
        mag = np.abs(t).copy()
        mag[fixed_image] = -1.0
        i, k = np.unravel_index(int(np.argmax(mag)), mag.shape)
        return Gauge(fixed_image=fixed_image, scale_image=int(i), scale_axis=int(k))

    # ------------------------------------------------------------------ sub-problems
    def track_problems(self, t: np.ndarray) -> QuotientProblems:
        """Per-point (P0) problems given the translations: n = 3, CSR by track."""
        ti = t[self.image]
        a = np.einsum("mjk,mk->mj", self.At, ti)
        b = np.einsum("mk,mk->m", self.Bt, ti)
        return QuotientProblems(self.AX, a, self.BX, b, self.track_offsets)

    def camera_problems(self, X: np.ndarray, images: np.ndarray
                        ) -> tuple[QuotientProblems, np.ndarray]:
        """Per-camera (P0) problems given the points (n = 3, the translation), for ``images``.

        Returns the problems and the observation rows they hold (CSR by image, in the order
        of ``images``). Every listed image must have at least one observation.
        """
        order, offs = self.image_order
        images = np.asarray(images, dtype=np.int64)
        lengths = offs[images + 1] - offs[images]
        new_off = offsets_from_lengths(lengths)
        rows = order[np.repeat(offs[images] - new_off[:-1], lengths) + np.arange(new_off[-1])]
        Xp = X[self.track[rows]]
        a = np.einsum("mjk,mk->mj", self.AX[rows], Xp)
        b = np.einsum("mk,mk->m", self.BX[rows], Xp)
        return QuotientProblems(self.At[rows], a, self.Bt[rows], b, new_off), rows

    # ------------------------------------------------------------------ sparse linear rows
    def free_images(self, fixed_image: int) -> np.ndarray:
        """Images whose translation is an unknown (all but the fixed one)."""
        return np.array([i for i in range(self.num_images) if i != fixed_image], dtype=np.int64)

    def linear_rows(self, fixed_image: int = 0
                    ) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix]:
        """The numerators and depths as sparse linear maps of the free unknowns.

        Unknown vector layout: ``[t_j for the free images j (3 each), X_0, ..., X_{P-1}]``
        (3 (I - 1) + 3 P). The fixed image's translation is 0.

        Returns N1 (M, n), N2 (M, n) (numerators j = 1, 2) and D (M, n) (depths).
        """
        M, I, P = self.num_observations, self.num_images, self.num_points
        col_of_image = np.full(I, -1, dtype=np.int64)
        col_of_image[self.free_images(fixed_image)] = 3 * np.arange(I - 1)
        nt = 3 * (I - 1)
        n = nt + 3 * P
        has_t = col_of_image[self.image] >= 0
        rows_all = np.arange(M)
        cX = nt + 3 * self.track[:, None] + np.arange(3)          # (M, 3)
        cT = col_of_image[self.image][:, None] + np.arange(3)     # (M, 3)

        def build(vx: np.ndarray, vt: np.ndarray) -> sp.csr_matrix:
            r = np.concatenate([np.repeat(rows_all, 3), np.repeat(rows_all[has_t], 3)])
            c = np.concatenate([cX.ravel(), cT[has_t].ravel()])
            v = np.concatenate([vx.ravel(), vt[has_t].ravel()])
            return sp.csr_matrix((v, (r, c)), shape=(M, n))

        return (build(self.AX[:, 0], self.At[:, 0]), build(self.AX[:, 1], self.At[:, 1]),
                build(self.BX, self.Bt))

    def pack(self, t: np.ndarray, X: np.ndarray, fixed_image: int = 0) -> np.ndarray:
        """The unknown vector of ``linear_rows`` from t (I, 3), X (P, 3)."""
        return np.concatenate([t[self.free_images(fixed_image)].ravel(), X.ravel()])

    def unpack(self, x: np.ndarray, fixed_image: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """t (I, 3) (the fixed image's = 0) and X (P, 3) from the ``linear_rows`` vector."""
        I = self.num_images
        t = np.zeros((I, 3))
        t[self.free_images(fixed_image)] = x[:3 * (I - 1)].reshape(-1, 3)
        return t, x[3 * (I - 1):].reshape(-1, 3).copy()


# ============================================================================ from a scene
@dataclass
class SfmProblem:
    """The known-rotation problem cut out of a scene."""

    system: KnownRotationSystem
    images: np.ndarray
    """(I,) scene indices of the images in the problem (problem image k = scene image
    images[k]; k = 0 is the gauge's fixed image)."""
    tracks: np.ndarray
    """(P,) scene indices of the tracks in the problem."""
    obs: np.ndarray
    """(M,) scene observation rows in the problem (CSR by problem track)."""
    dropped_tracks: dict[str, int]
    """Tracks left out and why: 'fewer_than_2_views', 'other_component'."""
    other_images: np.ndarray
    """Scene indices of images outside the problem (``largest_component`` only)."""
    other_tracks: np.ndarray
    """Scene indices of usable tracks outside the problem (``largest_component`` only)."""
    num_components: int

    @property
    def num_unknowns(self) -> int:
        """Unknowns after the first camera's translation is fixed: 3 (I - 1) + 3 P (the
        paper's count for the Dinosaur, 15054); the scale fixes one more."""
        return 3 * (self.system.num_images - 1) + 3 * self.system.num_points


def _image_label(scene: Scene, i: int) -> str:
    name = scene.img_names[i] if i < len(scene.img_names) else ""
    iid = int(scene.img_ids[i])
    return f"image {name!r} (id {iid})" if name else f"image id {iid}"


def prepare_problem(scene: Scene, largest_component: bool = False) -> SfmProblem:
    """Cut the known-rotation problem out of ``scene``; ``ModelError`` for bad input.

    Refused: fewer than 2 registered images; an image with fewer than 2 usable
    observations (its translation is undetermined); a view graph (images linked by shared
    tracks) in several connected components, unless ``largest_component``.
    """
    src = scene.meta.get("path")
    I = scene.num_images
    if I < 2:
        raise ModelError(src, f"known-rotation SfM needs at least 2 registered images; "
                              f"the model has {I}")
    uv = ideal_observations(scene)
    valid = np.isfinite(uv).all(axis=1)
    track_of = scene.obs_track
    P = scene.num_points
    # usable track: >= 2 valid observations in >= 2 distinct images
    vobs = np.flatnonzero(valid)
    pair = np.unique(track_of[vobs] * I + scene.obs_image[vobs])
    n_img = np.bincount(pair // I, minlength=P)
    n_obs = np.bincount(track_of[vobs], minlength=P)
    usable = (n_img >= 2) & (n_obs >= 2)
    dropped = {"fewer_than_2_views": int(np.sum(~usable))}
    keep_obs = valid & usable[track_of]
    # view graph: images and tracks as nodes of one bipartite graph, observations as edges
    ko = np.flatnonzero(keep_obs)
    adj = sp.csr_matrix((np.ones(ko.size), (scene.obs_image[ko], I + track_of[ko])),
                        shape=(I + P, I + P))
    from scipy.sparse.csgraph import connected_components

    ncomp, label = connected_components(adj, directed=False)
    img_label = label[:I]
    comps, comp_size = np.unique(img_label, return_counts=True)
    obs_per_image = np.bincount(scene.obs_image[ko], minlength=I)
    if comps.size > 1:
        order = np.argsort(-comp_size, kind="stable")
        if not largest_component:
            lonely = [_image_label(scene, i) for i in np.flatnonzero(obs_per_image == 0)[:3]]
            extra = f"; {', '.join(lonely)} {'has' if len(lonely) == 1 else 'have'} no usable " \
                    "observations" if lonely else ""
            sizes = ", ".join(str(int(s)) for s in comp_size[order][:8])
            raise ModelError(src, f"the view graph is disconnected: {comps.size} components of "
                                  f"{sizes} images (images are linked by shared tracks){extra}; "
                                  "translations of different components have no common scale. "
                                  "Pass --largest-component to re-estimate the largest one only")
        main = comps[order[0]]
        in_problem = img_label == main
    else:
        in_problem = np.ones(I, dtype=bool)
    images = np.flatnonzero(in_problem)
    few = images[obs_per_image[images] < 2]
    if few.size:
        raise ModelError(src, f"{_image_label(scene, int(few[0]))} has "
                              f"{int(obs_per_image[few[0]])} usable observation(s): its "
                              "translation is undetermined (at least 2 are needed)")
    seen_in_problem = np.unique(track_of[ko][in_problem[scene.obs_image[ko]]])
    track_in = usable & np.isin(np.arange(P), seen_in_problem)
    dropped["other_component"] = int(np.sum(usable & ~track_in))
    obs = np.flatnonzero(keep_obs & track_in[track_of])
    tracks = np.flatnonzero(track_in)
    lengths = np.bincount(track_of[obs], minlength=P)[tracks]
    offsets = offsets_from_lengths(lengths)
    remap = np.full(I, -1, dtype=np.int64)
    remap[images] = np.arange(images.size)
    K = intrinsic_matrices(scene)[scene.img_camera[images]]
    system = KnownRotationSystem.from_arrays(K, scene.img_R[images], uv[obs],
                                             remap[scene.obs_image[obs]], offsets)
    return SfmProblem(system=system, images=images, tracks=tracks, obs=obs, dropped_tracks=dropped,
                      other_images=np.flatnonzero(~in_problem),
                      other_tracks=np.flatnonzero(usable & ~track_in),
                      num_components=int(comps.size))


def _f64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


@nb.njit(cache=True, nogil=True)
def _numerators_depths_kernel(AX, At, BX, Bt, image, track, t, X, num, depth):
    """Numerators num (M, 2) and depths depth (M,) of every observation, into the buffers
    (one pass, with no numpy temporaries per observation)."""
    for m in range(image.shape[0]):
        i, p = image[m], track[m]
        for j in range(2):
            num[m, j] = ((AX[m, j, 0] * X[p, 0] + AX[m, j, 1] * X[p, 1] + AX[m, j, 2] * X[p, 2])
                         + (At[m, j, 0] * t[i, 0] + At[m, j, 1] * t[i, 1]
                            + At[m, j, 2] * t[i, 2]))
        depth[m] = ((BX[m, 0] * X[p, 0] + BX[m, 1] * X[p, 1] + BX[m, 2] * X[p, 2])
                    + (Bt[m, 0] * t[i, 0] + Bt[m, 1] * t[i, 1] + Bt[m, 2] * t[i, 2]))


@nb.njit(cache=True, nogil=True)
def _cost_kernel(AX, At, BX, Bt, image, track, t, X):
    """Sum of squared residuals, inf if a depth is not > 0. The sum is compensated
    (Neumaier): the joint LM's ftol compares cost differences of 1e-13 relative, and a
    plain running sum over 10^6 terms has rounding errors of that size."""
    total = 0.0
    comp = 0.0
    for m in range(image.shape[0]):
        i, p = image[m], track[m]
        d = ((BX[m, 0] * X[p, 0] + BX[m, 1] * X[p, 1] + BX[m, 2] * X[p, 2])
             + (Bt[m, 0] * t[i, 0] + Bt[m, 1] * t[i, 1] + Bt[m, 2] * t[i, 2]))
        if not d > 0.0:
            return np.inf
        for j in range(2):
            n = ((AX[m, j, 0] * X[p, 0] + AX[m, j, 1] * X[p, 1] + AX[m, j, 2] * X[p, 2])
                 + (At[m, j, 0] * t[i, 0] + At[m, j, 1] * t[i, 1] + At[m, j, 2] * t[i, 2]))
            r = n / d
            v = r * r
            s = total + v
            if abs(total) >= v:
                comp += (total - s) + v
            else:
                comp += (v - s) + total
            total = s
    return total + comp
