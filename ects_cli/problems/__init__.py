"""Batched (P0) problems and their builders, one module per task.

``QuotientProblems`` (``quotient.py``) holds many small problems of the paper's form (P0);
``triangulation.py``, ``resection.py`` and ``known_rotation.py`` build them from arrays.
"""

from .quotient import QuotientProblems
from .triangulation import (IdealTracks, TrackProblems, gathered_triangulation_problems,
                            ideal_tracks, scene_track_problems, track_problems,
                            triangulation_problems)

__all__ = ["IdealTracks", "QuotientProblems", "TrackProblems",
           "gathered_triangulation_problems", "ideal_tracks", "scene_track_problems",
           "track_problems", "triangulation_problems"]
