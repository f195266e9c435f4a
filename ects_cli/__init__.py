"""ects: re-estimate sparse multi-view models with Enhanced Continuous Tabu Search."""

from .errors import ModelError
from .scene import Scene

__version__ = "0.1.0"

__all__ = ["ModelError", "Scene", "__version__"]
