"""The knobs of the synthetic scenes, in one frozen dataclass so a generated scene can record them.

Distances are metres, angles degrees, image sizes pixels, intensities 8-bit levels. The defaults
give the embedded demo's scenes: small images (the ``cpu`` profile works at 240 px height), about
60 mapping and 20 query frames, and a metric scale at which a 5 cm / 5 deg recall is neither
trivially reached nor hopeless for ACE.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any

from scrbench.errors import ScrbenchError

#: Bump when a change to the generator changes the files it writes (cached scenes are then redone).
#: 4: the queries are a later walk of their own, 0.5-1.5 m off the mapping path, at other heights and
#: headings (they were between mapping frames, at most 25 cm off): the scenes of version 3 and 4 differ.
GENERATOR_VERSION = "4"

KINDS = ("outdoor", "indoor")


@dataclass(frozen=True)
class SyntheticConfig:
    """Everything that decides a synthetic scene's files, apart from its kind and seed."""

    # camera
    width: int = 320
    height: int = 240
    focal: float | None = None          # px; None: 0.82 x width (about 63 deg horizontal field of view)
    # frames
    n_mapping: int = 60
    n_query: int = 20
    frame_interval_s: float = 1.0       # time between frames; moving objects advance with it
    # the query walk: every query centre lies this far (metres, least and most) from the mapping path
    # (the polyline through the mapping centres of each walk), as a later visit of a real place would
    query_off_path_m: tuple[float, float] = (0.5, 1.5)
    query_rotation_deg: float = 8.0     # largest extra yaw/pitch jitter of a query on top of its walk's heading
    # outdoor street
    street_length: float = 30.0         # along x; buildings continue 6 m beyond both ends
    street_width: float = 14.0          # facade to facade (before setbacks)
    sidewalk_width: float = 2.5
    building_width: tuple[float, float] = (6.0, 12.0)
    building_height: tuple[float, float] = (7.0, 16.0)
    n_pedestrians: int = 10
    n_cars: int = 4
    # indoor room
    room_size: tuple[float, float, float] = (6.0, 5.0, 3.0)   # x, y, height
    n_posters: int = 14
    n_rugs: int = 2
    n_furniture: int = 5
    n_movers: int = 3
    # indoor lighting change of the query split (the mapping split has gain 1, no tint)
    query_gain: float = 0.72
    query_tint: tuple[float, float, float] = (1.08, 0.97, 0.82)
    # texture resolution and sensor
    texel_m: float = 0.025              # texture sample spacing on static surfaces
    blur_sigma_px: float = 0.6
    noise_sigma: float = 2.0            # Gaussian sensor noise, 8-bit levels
    exposure_jitter: float = 0.03       # per-frame gain jitter (relative)

    def __post_init__(self) -> None:
        if self.width < 16 or self.height < 16:
            raise ScrbenchError(f"synthetic image size must be at least 16x16, got {self.width}x{self.height}")
        if self.n_mapping < 1 or self.n_query < 1:
            raise ScrbenchError(
                f"synthetic scenes need at least one mapping and one query frame, "
                f"got {self.n_mapping} and {self.n_query}"
            )
        lo, hi = self.query_off_path_m
        if not 0.0 <= lo < hi:
            raise ScrbenchError(f"query_off_path_m must be two distances 0 <= least < most, "
                                f"got {self.query_off_path_m}")
        if self.focal is not None and self.focal <= 0:
            raise ScrbenchError(f"focal length must be positive, got {self.focal}")
        if self.street_length <= 0 or self.street_width <= 2 * self.sidewalk_width + 2:
            raise ScrbenchError("street must be longer than 0 m and wider than both sidewalks plus 2 m")
        if min(self.room_size) <= 1.5:
            raise ScrbenchError(f"room must be larger than 1.5 m in every direction, got {self.room_size}")
        if min(self.n_pedestrians, self.n_cars, self.n_posters, self.n_rugs, self.n_furniture,
               self.n_movers) < 0:
            raise ScrbenchError("object counts must not be negative")

    @property
    def focal_px(self) -> float:
        return float(self.focal) if self.focal is not None else 0.82 * self.width

    def replace(self, **changes: Any) -> SyntheticConfig:
        return dataclasses.replace(self, **changes)

    def to_json(self) -> dict[str, Any]:
        """Plain JSON values (tuples become lists), as stored in scene.json and compared on reuse."""
        return json.loads(json.dumps(dataclasses.asdict(self)))
