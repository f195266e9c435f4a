"""Tracks split into chunks over a Dask distributed cluster (other cores or other machines).

The data path is one-way and lean: the cameras and poses (a Scene without tracks or
keypoints, a few KiB per image) are scattered once to every worker; each chunk then
travels as plain numpy arrays (its observations' image indices and pixels, CSR offsets,
stored points, global track ids), is solved by ``triangulate_tracks`` on a worker with the
chunk's global track ids, and comes back as arrays. The scheduler only routes futures; it
never holds the scene. Results are the same, bit for bit, as one in-process run, because
every random draw is seeded by (seed, global track id).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import replace

import numpy as np

from ..errors import UsageError
from ..scene import Scene
from ..solvers.bisection import concatenate_results
from .base import ProgressFn
from .tracks import TrackSolution, TriangulateOptions, triangulate_tracks

#: per-track arrays of a TrackSolution (the others are per observation or summaries)
_PER_TRACK = ("xyz", "reason", "box_status", "iterations", "certified", "certificate_reason",
              "cost_ideal", "fast_path", "recentred")


def cameras_only(scene: Scene) -> Scene:
    """The scene's cameras and poses, without tracks, points or keypoints."""
    empty = np.zeros(0, dtype=np.int64)
    return dataclasses.replace(
        scene, obs_image=empty, obs_xy=np.zeros((0, 2)), obs_keypoint=empty,
        track_offsets=np.zeros(1, dtype=np.int64), points_xyz=np.zeros((0, 3)),
        points_rgb=np.zeros((0, 3), dtype=np.uint8), point_ids=empty, kp_xy=None,
        kp_offsets=None, meta={})


def chunk_arrays(scene: Scene, start: int, stop: int) -> dict[str, np.ndarray]:
    """The arrays of tracks ``start:stop`` that a worker needs (observations in CSR)."""
    a, b = int(scene.track_offsets[start]), int(scene.track_offsets[stop])
    return {"obs_image": scene.obs_image[a:b], "obs_xy": scene.obs_xy[a:b],
            "track_offsets": scene.track_offsets[start:stop + 1] - a,
            "points_xyz": scene.points_xyz[start:stop]}


def _solve_chunk(cameras: Scene, arrays: dict[str, np.ndarray], options: TriangulateOptions,
                 track_ids: np.ndarray) -> TrackSolution:
    n = arrays["points_xyz"].shape[0]
    m = arrays["obs_image"].shape[0]
    scene = dataclasses.replace(
        cameras, obs_image=arrays["obs_image"], obs_xy=arrays["obs_xy"],
        obs_keypoint=np.zeros(m, dtype=np.int64), track_offsets=arrays["track_offsets"],
        points_xyz=arrays["points_xyz"], points_rgb=np.zeros((n, 3), dtype=np.uint8),
        point_ids=np.asarray(track_ids, dtype=np.int64))
    return triangulate_tracks(scene, options, None, track_ids)


def _merge(scene: Scene, parts: list[tuple[int, int, TrackSolution]]) -> TrackSolution:
    """One TrackSolution of the whole scene from the chunks' (start, stop, solution)."""
    parts = sorted(parts, key=lambda p: p[0])
    first = parts[0][2]
    fields: dict = {}
    for name in _PER_TRACK:
        if getattr(first, name) is None:
            fields[name] = None
            continue
        fields[name] = np.concatenate([getattr(sol, name) for _, _, sol in parts])
    timings: dict[str, float] = {}
    for _, _, sol in parts:
        for k, v in sol.timings.items():
            timings[k] = timings.get(k, 0.0) + v
    out = TrackSolution(timings=timings, **fields)
    if first.detached is not None:
        out.detached = np.concatenate([sol.detached for _, _, sol in parts])
        counts: dict[str, int] = {}
        for _, _, sol in parts:
            for k, v in (sol.outlier_counts or {}).items():
                counts[k] = counts.get(k, 0) + v
        out.outlier_counts = counts
    bis = [(s, sol) for s, _, sol in parts if sol.bisection is not None]
    if bis:
        out.bisection = concatenate_results([sol.bisection for _, sol in bis])
        out.bisected = np.concatenate([s + sol.bisected for s, sol in bis])
    return out


def check_address(address: str) -> str:
    """``address`` if it reads as a Dask scheduler address (``tcp://host:port``, tls, ws,
    wss, ucx; or 'local'); else UsageError naming ``--dask``."""
    from urllib.parse import urlsplit

    if address == "local":
        return address
    try:
        parts = urlsplit(address)
        port = parts.port
    except ValueError as err:
        raise UsageError(f"--dask: {address!r} is not an address ({err}); give "
                         "tcp://host:port or 'local'") from None
    if parts.scheme not in ("tcp", "tls", "ws", "wss", "ucx") or not parts.hostname \
            or port is None or parts.path not in ("", "/"):
        raise UsageError(f"--dask: {address!r} is not a scheduler address; give "
                         "tcp://host:port (or tls://, ws://, wss://, ucx://) or 'local'")
    return address


def connect(address: str, timeout_s: float):
    """A ``dask.distributed.Client`` of the scheduler at ``address``, within ``timeout_s``
    seconds; UsageError naming ``--dask`` where nothing answers in time or the peer is not
    a Dask scheduler (an HTTP server, say). The connection runs in a daemon thread waited
    for with the deadline, so that a peer that never answers cannot hang the run."""
    import threading

    from dask.distributed import Client

    check_address(address)
    box: dict = {}

    def attempt() -> None:
        try:
            box["client"] = Client(address, timeout=f"{timeout_s}s", set_as_default=False)
        except BaseException as err:  # noqa: BLE001 - reported below, in one line
            box["error"] = err

    worker = threading.Thread(target=attempt, daemon=True, name="ects-dask-connect")
    worker.start()
    worker.join(timeout_s + 1.0)
    if "client" in box:
        return box["client"]
    err = box.get("error")
    why = (f": {type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"[:200]
           if err is not None else ": nothing answered as a Dask scheduler")
    raise UsageError(f"--dask: cannot reach a Dask scheduler at {address} within "
                     f"{timeout_s:g} s (--dask-timeout){why}")


def triangulate_tracks_dask(scene: Scene, options: TriangulateOptions,
                            progress: ProgressFn | None = None,
                            track_ids: np.ndarray | None = None) -> TrackSolution:
    """``triangulate_tracks`` with chunks of ``options.chunk_tracks`` tracks on Dask.

    ``options.dask`` is a scheduler address (``tcp://host:8786``: a cluster started with
    ``dask scheduler`` and ``dask worker``, scripts/dask_cluster.sh), or 'local' to start a
    LocalCluster of ``options.workers`` single-threaded processes on this machine.
    """
    from dask.distributed import Client, LocalCluster, as_completed

    ids = np.arange(scene.num_points, dtype=np.int64) if track_ids is None \
        else np.asarray(track_ids, dtype=np.int64)
    cluster = None
    if options.dask == "local":
        cluster = LocalCluster(n_workers=options.workers or os.cpu_count() or 1,
                               threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    else:
        client = connect(options.dask, options.dask_timeout)
    worker_options = replace(options, dask=None, workers=1)
    try:
        cams = client.scatter(cameras_only(scene), broadcast=True)
        chunk = max(1, int(options.chunk_tracks))
        futures = {}
        for s in range(0, scene.num_points, chunk):
            e = min(s + chunk, scene.num_points)
            # one object (a dict scattered as such would be stored under its own keys)
            [arrays] = client.scatter([chunk_arrays(scene, s, e)])
            fut = client.submit(_solve_chunk, cams, arrays, worker_options, ids[s:e], pure=False)
            futures[fut] = (s, e)
        parts, done = [], 0
        for fut in as_completed(futures):
            s, e = futures[fut]
            parts.append((s, e, fut.result()))
            done += e - s
            if progress:
                progress("triangulate (dask)", done, scene.num_points)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    if not parts:
        return triangulate_tracks(scene, replace(options, dask=None), None, ids)
    return _merge(scene, parts)
