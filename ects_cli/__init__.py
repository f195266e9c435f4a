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

from .errors import ModelError, NumericalError, UsageError

__version__ = "0.1.0"

#: the public names and the modules that define them, imported at their first use (PEP 562):
#: a process that needs only part of the package (a kernel-compile process of
#: ``solvers.compile``) does not import every task, scipy and pycolmap for nothing
_LAZY = {"convert_model": "api", "model_info": "api", "load_model": "io", "save_model": "io",
         "Scene": "scene", "ModelFiles": "tasks.base", "ResectionResult": "tasks.resect", "ResectOptions": "tasks.resect",
         "resect_model": "tasks.resect", "SfmOptions": "tasks.sfm", "SfmResult": "tasks.sfm",
         "sfm_known_rotations_model": "tasks.sfm", "TriangulateOptions": "tasks.triangulate",
         "TriangulationResult": "tasks.triangulate", "triangulate_model": "tasks.triangulate"}

__all__ = ["ModelError", "NumericalError", "UsageError", *_LAZY, "__version__"]


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
