"""Scene model and readers: ACE layout, Cambridge Landmarks raw, Indoor6 raw, COLMAP, synthetic scenes.

Note: this top-level package is called ``datasets`` (as DESIGN.md lays out the repository) and so
shadows Hugging Face's ``datasets`` package when both are installed in one environment.
"""

from datasets.errors import DataError, ScrbenchError
from datasets.scene import Frame, Scene

__all__ = ["DataError", "Frame", "Scene", "ScrbenchError"]
