"""Batched (P0) problems and their builders, one module per task.

``QuotientProblems`` (``quotient.py``) holds many small problems of the paper's form (P0);
``triangulation.py``, ``resection.py`` and ``known_rotation.py`` build them from arrays.
"""

from .quotient import QuotientProblems
from .triangulation import (gathered_triangulation_problems, scene_track_problems,
                            triangulation_problems)

__all__ = ["QuotientProblems", "gathered_triangulation_problems", "scene_track_problems",
           "triangulation_problems"]
