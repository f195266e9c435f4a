"""A rendered picture of a scene's points and cameras (open3d, offscreen) for report.html.

This is the one place open3d is used: numpy writes the PLY and matplotlib draws the plots,
but a lit 3-D view of the cloud with the camera frusta needs a renderer. open3d is imported
here, lazily; it needs system libraries (libusb, and Vulkan/EGL for offscreen rendering)
that pip cannot install, so any failure is the caller's to report in one line, never fatal.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the child process runs this file alone: numpy and open3d only
    from ..scene import Scene

#: the picture's file name beside report.html
PICTURE_FILE = "cloud.png"


def _frusta(scene: "Scene", size: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (5 I, 3) and line indices (8 I, 2) of a small pyramid per camera."""
    C = scene.camera_centers()
    corners = np.array([[-1, -0.75, 1.5], [1, -0.75, 1.5], [1, 0.75, 1.5], [-1, 0.75, 1.5]])
    # camera -> world: X = R^T (x_cam - t) = R^T x_cam + C
    tips = np.einsum("nji,kj->nki", scene.img_R, corners * size) + C[:, None, :]
    verts = np.concatenate([C[:, None, :], tips], axis=1).reshape(-1, 3)
    base = 5 * np.arange(scene.num_images)[:, None]
    pattern = np.array([[0, 1], [0, 2], [0, 3], [0, 4], [1, 2], [2, 3], [3, 4], [4, 1]])
    lines = (base[:, :, None] + pattern[None, :, :]).reshape(-1, 2)
    return verts, lines


def render_cloud(scene: "Scene", path: str | os.PathLike, width: int = 960,
                 height: int = 720) -> Path:
    """Render the points (their colours; grey where all are black) and the cameras to a PNG.

    Raises whatever open3d raises when it cannot load or render (``ImportError``,
    ``OSError`` for a missing system library, ``RuntimeError`` without a Vulkan/EGL device).
    """
    import open3d as o3d
    from open3d.visualization import rendering

    path = Path(path)
    xyz = np.asarray(scene.points_xyz, dtype=np.float64)
    finite = np.isfinite(xyz).all(axis=1)
    xyz = xyz[finite]
    if xyz.shape[0] == 0:
        raise ValueError("no points to render")
    # robust extent: the central 98 % of the points (far outliers would shrink the view)
    lo, hi = np.percentile(xyz, 1, axis=0), np.percentile(xyz, 99, axis=0)
    centre = 0.5 * (lo + hi)
    extent = float(np.linalg.norm(hi - lo)) or 1.0
    rgb = np.asarray(scene.points_rgb, dtype=np.float64)[finite] / 255.0
    if not np.any(rgb):
        rgb = np.full(xyz.shape, 0.15)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    cloud.colors = o3d.utility.Vector3dVector(rgb)
    renderer = rendering.OffscreenRenderer(width, height)
    try:
        renderer.scene.set_background([1.0, 1.0, 1.0, 1.0])
        mat = rendering.MaterialRecord()
        mat.shader = "defaultUnlit"
        mat.point_size = 3.0
        renderer.scene.add_geometry("points", cloud, mat)
        if scene.num_images:
            verts, lines = _frusta(scene, 0.04 * extent)
            frusta = o3d.geometry.LineSet(o3d.utility.Vector3dVector(verts),
                                          o3d.utility.Vector2iVector(lines))
            frusta.paint_uniform_color([0.84, 0.15, 0.16])
            lmat = rendering.MaterialRecord()
            lmat.shader = "unlitLine"
            lmat.line_width = 1.5
            renderer.scene.add_geometry("cameras", frusta, lmat)
        # look from the mean camera position (or from above the cloud) at its centre
        C = scene.camera_centers()
        eye = centre + np.array([0.0, 0.0, -extent])
        if scene.num_images:
            dist = np.linalg.norm(C - centre, axis=1)
            eye = C.mean(axis=0)
            # cameras all around the object (a turntable): look from the first camera
            if np.linalg.norm(eye - centre) < 0.3 * np.median(dist):
                eye = C[0]
        # just behind the camera(s), so that the cloud is seen the way they saw it
        eye = centre + (eye - centre) * 1.35
        up = -scene.img_R[:, 1, :].mean(axis=0) if scene.num_images else np.array([0, -1.0, 0])
        renderer.setup_camera(50.0, centre.astype(np.float32), eye.astype(np.float32),
                              up.astype(np.float32))
        image = renderer.render_to_image()
        if not o3d.io.write_image(str(path), image):
            raise RuntimeError("open3d could not write the picture")
    finally:
        del renderer
    return path


class PictureJob:
    """``render_cloud`` in a child process, started now and joined by ``finish``, so that the
    picture is drawn while the parent writes the model and its plots (a renderer that cannot
    load a GPU/Vulkan driver may abort the process rather than raise, hence a process)."""

    def __init__(self, scene: "Scene", folder: Path, timeout_s: float = 120.0) -> None:
        import subprocess
        import sys
        import tempfile
        import time

        self.out = Path(folder) / PICTURE_FILE
        self.timeout_s = timeout_s
        self.started = time.perf_counter()
        self._tmp = tempfile.TemporaryDirectory(prefix="ects-picture-")
        data = Path(self._tmp.name) / "scene.npz"
        np.savez(data, xyz=scene.points_xyz, rgb=scene.points_rgb, R=scene.img_R, t=scene.img_t)
        # this file alone, not the package: the child imports numpy and open3d only
        self._proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), str(data),
                                       str(self.out)], stdout=subprocess.DEVNULL,
                                      stderr=subprocess.PIPE, text=True)
        self.seconds = 0.0

    def cancel(self) -> None:
        """Stop the child (the output is abandoned: an error or a signal) and clean up."""
        if self._proc.returncode is None:   # not yet joined by ``finish``
            self._proc.kill()
            self._proc.communicate()
        self._tmp.cleanup()

    def finish(self) -> tuple[Path | None, str | None]:
        """Wait for the child: (the picture's path, None), or (None, one line saying why
        there is no picture). ``seconds``: the child's wall time from the start."""
        import subprocess
        import time

        try:
            left = max(1.0, self.timeout_s - (time.perf_counter() - self.started))
            _, err = self._proc.communicate(timeout=left)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.communicate()
            return None, (f"no picture of the cloud: the renderer did not finish in "
                          f"{self.timeout_s:.0f} s")
        finally:
            self.seconds = time.perf_counter() - self.started
            self._tmp.cleanup()
        if self._proc.returncode == 0 and self.out.is_file():
            return self.out, None
        lines = [ln for ln in (err or "").strip().splitlines() if ln.strip()]
        why = lines[-1] if lines else f"the renderer exited with status {self._proc.returncode}"
        return None, f"no picture of the cloud (open3d): {why[:300]}"


def _main(argv: list[str]) -> int:
    render_cloud(_PictureScene(np.load(argv[0])), argv[1])
    return 0


class _PictureScene:
    """The few fields of a Scene that ``render_cloud`` reads."""

    def __init__(self, data) -> None:
        self.points_xyz, self.points_rgb = data["xyz"], data["rgb"]
        self.img_R, self.img_t = data["R"], data["t"]
        self.num_images = int(self.img_R.shape[0])

    def camera_centers(self) -> np.ndarray:
        return -np.einsum("nji,nj->ni", self.img_R, self.img_t)


if __name__ == "__main__":
    import sys as _sys

    try:
        _sys.exit(_main(_sys.argv[1:]))
    except Exception as err:  # noqa: BLE001 - the parent reports it in one line
        print(f"{type(err).__name__}: {err}".splitlines()[0], file=_sys.stderr)
        _sys.exit(1)
