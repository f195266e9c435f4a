"""ects: re-estimate sparse multi-view models with Enhanced Continuous Tabu Search.

    >>> from ects_cli import triangulate_model
    >>> result = triangulate_model("sample_data/vgg_model_house")   # doctest: +SKIP
    >>> result.report["methods"]["ects"]["rms_px"]                   # doctest: +SKIP
"""

import os as _os

# numba's OpenMP threads spin after each parallel region by default; on a shared machine that
# steals the core the main thread needs between kernels (measured: Model House 4x slower
# with 2 threads than 1 under load). Passive waiting costs nothing when the machine is idle.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from .api import convert_model, model_info
from .errors import ModelError
from .io import load_model, save_model
from .scene import Scene
from .tasks.resect import ResectionResult, ResectOptions, resect_model
from .tasks.triangulate import TriangulateOptions, TriangulationResult, triangulate_model

__version__ = "0.1.0"

__all__ = ["ModelError", "ResectOptions", "ResectionResult", "Scene", "TriangulateOptions",
           "TriangulationResult", "convert_model", "load_model", "model_info", "resect_model",
           "save_model", "triangulate_model", "__version__"]
