"""ects: re-estimate sparse multi-view models with Enhanced Continuous Tabu Search.

    >>> from ects_cli import triangulate_model
    >>> result = triangulate_model("sample_data/vgg_model_house")   # doctest: +SKIP
    >>> result.report["methods"]["ects"]["rms_px"]                   # doctest: +SKIP
"""

import os as _os

# numba's OpenMP threads spin after each parallel region by default; on a shared machine that
# steals the core the main thread needs between kernels. Passive waiting costs nothing when
# the machine is idle.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# every dense system here is small (3x3 per track, a few hundred square in the SfM Schur
# step): threaded BLAS only adds contention. Takes effect when ects_cli is imported before
# numpy.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from .api import convert_model, model_info
from .errors import ModelError, NumericalError, UsageError
from .io import load_model, save_model
from .scene import Scene
from .tasks.base import ModelFiles
from .tasks.resect import ResectionResult, ResectOptions, resect_model
from .tasks.sfm import SfmOptions, SfmResult, sfm_known_rotations_model
from .tasks.triangulate import TriangulateOptions, TriangulationResult, triangulate_model

__version__ = "0.1.0"

__all__ = ["ModelError", "ModelFiles", "NumericalError", "UsageError", "ResectOptions",
           "ResectionResult", "Scene", "SfmOptions", "SfmResult", "TriangulateOptions",
           "TriangulationResult", "convert_model", "load_model", "model_info", "resect_model",
           "save_model", "sfm_known_rotations_model", "triangulate_model", "__version__"]
