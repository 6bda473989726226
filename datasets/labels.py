"""Per-pixel semantic label classes used by the synthetic scenes and the semantic error analysis."""

from __future__ import annotations

from enum import IntEnum


class Label(IntEnum):
    """Label values as stored (uint8) in a scene's ``labels/`` images."""

    TEXTURED = 0
    TEXTURELESS = 1
    DYNAMIC = 2
    SKY = 3

    @property
    def pretty(self) -> str:
        return self.name.lower().replace("textureless", "texture-less")


LABEL_NAMES: dict[int, str] = {int(label): label.pretty for label in Label}
