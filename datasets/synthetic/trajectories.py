"""Camera paths: mapping frames along a walk, query frames between them with small offsets.

Queries sit between mapping positions (never on them) and get extra position/rotation offsets, so
localizing one is a real problem, yet every query sees structure that the mapping frames saw.
Each frame also has a time stamp; moving objects are placed by it (queries come from a later visit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scrbench.datasets.sequences import query_walk_counts
from scrbench.datasets.synthetic.config import SyntheticConfig

Rng = np.random.Generator


@dataclass(frozen=True, eq=False)
class Shot:
    cam_to_world: np.ndarray
    time: float


def look(yaw: float, pitch: float, roll: float = 0.0) -> np.ndarray:
    """Camera-to-world rotation (OpenCV camera axes) of a camera looking along heading ``yaw``
    (about world z, 0 = +x) tilted up by ``pitch``, rolled by ``roll`` (radians)."""
    f = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)])
    right = np.cross(f, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(f, right)
    c, s = math.cos(roll), math.sin(roll)
    right, down = c * right + s * down, -s * right + c * down
    return np.stack([right, down, f], 1)


def pose(centre: np.ndarray, yaw: float, pitch: float, roll: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = look(yaw, pitch, roll)
    T[:3, 3] = centre
    return T


def _split_counts(n: int) -> tuple[int, int]:
    return n - n // 2, n // 2




def outdoor(rng: Rng, cfg: SyntheticConfig) -> tuple[list[Shot], list[Shot]]:
    """Walk along one sidewalk looking across the street (the view swinging +-35 deg up and down the
    street), then back along the other; queries scattered along both walks."""
    L, W, sw = cfg.street_length, cfg.street_width, cfg.sidewalk_width
    walk_y = W / 2 - sw / 2
    eye = 0.15 + 1.6

    def at(side: int, u: float, k: float) -> tuple[np.ndarray, float, float]:
        """Position, yaw and pitch at fraction u of the walk on ``side``; k is a phase for the swing."""
        x = 1.0 + (L - 2.0) * (u if side == 1 else 1.0 - u)
        centre = np.array([x, side * walk_y, eye + 0.05 * math.sin(0.9 * k)])
        yaw = -side * math.pi / 2 + math.radians(35) * math.sin(2 * math.pi * k / 12.0)
        pitch = math.radians(6.0 + 5.0 * math.sin(2 * math.pi * k / 17.0))
        return centre, yaw, pitch

    return _walks(rng, cfg, at)


def indoor(rng: Rng, cfg: SyntheticConfig) -> tuple[list[Shot], list[Shot]]:
    """Two loops around the middle of the room at different radii and heights, looking across the
    room (towards the far wall, the view swinging +-30 deg); queries scattered along both loops."""
    Rx, Ry, _ = cfg.room_size

    def at(loop: int, u: float, k: float) -> tuple[np.ndarray, float, float]:
        phi = 2 * math.pi * u + (0.0 if loop == 1 else 0.7)
        r = 0.24 if loop == 1 else 0.14
        centre = np.array([Rx / 2 + r * Rx * math.cos(phi), Ry / 2 + r * Ry * math.sin(phi),
                           (1.55 if loop == 1 else 1.3) + 0.1 * math.sin(3 * phi)])
        yaw = phi + math.pi + math.radians(30) * math.sin(4 * phi)
        pitch = math.radians(-12.0 + 6.0 * math.sin(3 * phi))
        return centre, yaw, pitch

    return _walks(rng, cfg, at)


def _walks(rng: Rng, cfg: SyntheticConfig, at) -> tuple[list[Shot], list[Shot]]:
    """Mapping frames evenly spaced on two walks (side/loop 1, then -1); each query placed at a random
    fraction between two mapping frames of one walk, plus offsets."""
    dt = cfg.frame_interval_s
    mapping: list[Shot] = []
    counts = _split_counts(cfg.n_mapping)
    k = 0
    for side, n in zip((1, -1), counts, strict=True):
        for i in range(n):
            centre, yaw, pitch = at(side, (i + 0.5) / n, float(k))
            roll = math.radians(float(rng.uniform(-2.0, 2.0)))
            mapping.append(Shot(pose(centre, yaw, pitch, roll), k * dt))
            k += 1
    queries: list[Shot] = []
    t0 = (cfg.n_mapping + 600) * dt  # a later visit: people and cars are elsewhere
    q_counts = query_walk_counts(cfg.n_query)
    j = 0
    for side, nq in zip((1, -1), q_counts, strict=True):
        n = counts[0] if side == 1 else counts[1]
        first = 0 if side == 1 else counts[0]
        for q in range(nq):
            # a fractional mapping index strictly between two mapping frames of this walk
            frac = (q + float(rng.uniform(0.2, 0.8))) / nq * max(n - 1, 1)
            frac = min(max(frac, 0.25), max(n - 1.25, 0.25))
            frac = math.floor(frac) + min(max(frac - math.floor(frac), 0.25), 0.75)
            centre, yaw, pitch = at(side, (frac + 0.5) / n, first + frac)
            centre = centre + rng.uniform(-1, 1, 3) * np.array([cfg.query_offset_m, cfg.query_offset_m, 0.1])
            yaw += math.radians(cfg.query_rotation_deg) * float(rng.uniform(-1, 1))
            pitch += math.radians(cfg.query_rotation_deg / 2) * float(rng.uniform(-1, 1))
            roll = math.radians(float(rng.uniform(-2.0, 2.0)))
            queries.append(Shot(pose(centre, yaw, pitch, roll), t0 + j * 3 * dt))
            j += 1
    return mapping, queries


TRAJECTORIES = {"outdoor": outdoor, "indoor": indoor}
