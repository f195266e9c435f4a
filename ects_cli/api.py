"""The Python API behind the CLI: ``from ects_cli import triangulate_model`` and friends."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from .io import load_model, save_model
from .metrics import reprojection_stats


def model_info(model: str | os.PathLike, input_format: str | None = None) -> dict[str, Any]:
    """Counts and reprojection statistics of a model, as ``ects info --json`` prints them."""
    scene = load_model(model, input_format)
    st = reprojection_stats(scene)
    rec: dict[str, Any] = {
        "path": str(model),
        "format": scene.meta.get("format"),
        "num_images": scene.num_images,
        "num_cameras": scene.num_cameras,
        "num_points": scene.num_points,
        "num_observations": scene.num_observations,
        "mean_track_length": float(np.mean(scene.track_lengths)) if scene.num_points else 0.0,
        "rms_px": st.rms_px,
        "mean_px": st.mean_px,
        "max_px": st.max_px,
        "median_px": st.median_px,
        "mean_track_rms_px": st.mean_track_rms_px,
        "num_behind": st.num_behind,
        "camera_models": sorted(set(scene.cam_model)),
    }
    notes = {k: v for k, v in scene.meta.items()
             if k.startswith("num_") or k in ("world_reflection", "bundler_image_size_source",
                                               "points_source", "layout")}
    if notes:
        rec["notes"] = notes
    return rec


def convert_model(model: str | os.PathLike, out: str | os.PathLike, to: str,
                  input_format: str | None = None, overwrite: bool = False) -> list[str]:
    """Convert a model to another format in a new folder; returns notes worth showing. The
    output folder is refused before the model is read (``tasks.base.check_output``)."""
    from .tasks.base import check_output

    check_output(out, overwrite, model, input_format)
    scene = load_model(model, input_format)
    save_model(scene, out, to, overwrite=overwrite)
    notes = []
    shift = scene.meta.get("colmap_export_skew_shift_px")
    if shift:
        notes.append(f"COLMAP cannot hold skew: dropping it moved reprojections by up to {shift:.4g} px")
    return notes
