"""Camera paths: mapping frames along two walks, query frames along a later walk of their own.

The queries are another visit, not frames in between the mapping ones: their walk keeps 0.5-1.5 m
(``SyntheticConfig.query_off_path_m``) from the mapping path (the polyline through each mapping walk's
centres), at other heights and with headings of its own, while looking at the structure the mapping
frames saw. So the mapping pose nearest a query (the ``nearest-camera`` reference) is off by about a
metre, as on a real scene revisited, and localizing a query means more than picking a mapping frame.
Each frame also has a time stamp; moving objects are placed by it (queries come from a later visit).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from scrbench.datasets.sequences import query_walk_counts
from scrbench.datasets.synthetic.config import SyntheticConfig
from scrbench.errors import ScrbenchError

Rng = np.random.Generator
#: (walk, fraction u along it, phase k) -> (centre, yaw, pitch): a mapping walk's camera.
MappingAt = Callable[[int, float, float], tuple[np.ndarray, float, float]]
#: (walk, u, phase k, rng, spread in [0, 1]) -> (centre, yaw, pitch): a query walk's camera, ``spread``
#: 0 on the walk's plan and 1 at its widest random departure from it.
QueryAt = Callable[[int, float, float, Rng, float], tuple[np.ndarray, float, float]]
#: Draws per query to find a centre inside ``query_off_path_m``, each a little wider than the last.
PLACEMENT_TRIES = 200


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
    """Mapping: walk along one sidewalk looking across the street (the view swinging +-35 deg up and
    down the street), then back along the other. Queries: a later walk along both sides nearer the
    street's middle (at the curb and on the road's edge), 1.2-2.0 m above the ground it stands on,
    swinging its view +-40 deg at another rate and tilted otherwise."""
    L, W, sw = cfg.street_length, cfg.street_width, cfg.sidewalk_width
    walk_y = W / 2 - sw / 2
    road_half = W / 2 - sw
    curb_h = 0.15  # the sidewalks' height (scenes.build_outdoor)
    eye = curb_h + 1.6

    def along(side: int, u: float) -> float:
        return 1.0 + (L - 2.0) * (u if side == 1 else 1.0 - u)

    def at(side: int, u: float, k: float) -> tuple[np.ndarray, float, float]:
        """Position, yaw and pitch at fraction u of the walk on ``side``; k is a phase for the swing."""
        centre = np.array([along(side, u), side * walk_y, eye + 0.05 * math.sin(0.9 * k)])
        yaw = -side * math.pi / 2 + math.radians(35) * math.sin(2 * math.pi * k / 12.0)
        pitch = math.radians(6.0 + 5.0 * math.sin(2 * math.pi * k / 17.0))
        return centre, yaw, pitch

    def query_at(side: int, u: float, k: float, rng: Rng, spread: float) -> tuple[np.ndarray, float, float]:
        """The query walk: planned 0.65-1.35 m nearer the road than the mapping line, weaving, its
        height weaving too; ``spread`` widens a random departure from that plan (up to +-0.7 m across,
        +-0.4 m in height)."""
        inward = 1.0 + 0.35 * math.sin(2 * math.pi * 2.0 * u + 0.6 * side) + 0.7 * spread * float(rng.uniform(-1, 1))
        y = side * (walk_y - inward)
        ground = curb_h if abs(y) >= road_half else 0.0
        height = 1.6 + 0.3 * math.sin(2 * math.pi * 1.5 * u + 1.1) + 0.4 * spread * float(rng.uniform(-1, 1))
        centre = np.array([along(side, u), y, ground + height])
        yaw = -side * math.pi / 2 + math.radians(40) * math.sin(2 * math.pi * k / 9.0 + 1.3)
        pitch = math.radians(4.0 + 6.0 * math.sin(2 * math.pi * k / 13.0 + 0.5))
        return centre, yaw, pitch

    return _walks(rng, cfg, at, query_at)


def indoor(rng: Rng, cfg: SyntheticConfig) -> tuple[list[Shot], list[Shot]]:
    """Mapping: two loops around the middle of the room at different radii and heights (1.55 and
    1.3 m), looking across the room (towards the far wall, the view swinging +-30 deg). Queries: a
    later walk around the room's middle inside both loops, held higher (about 1.75-2.15 m) and
    looking further down, its view swinging at another rate."""
    Rx, Ry, _ = cfg.room_size

    def at(loop: int, u: float, k: float) -> tuple[np.ndarray, float, float]:
        phi = 2 * math.pi * u + (0.0 if loop == 1 else 0.7)
        r = 0.24 if loop == 1 else 0.14
        centre = np.array([Rx / 2 + r * Rx * math.cos(phi), Ry / 2 + r * Ry * math.sin(phi),
                           (1.55 if loop == 1 else 1.3) + 0.1 * math.sin(3 * phi)])
        yaw = phi + math.pi + math.radians(30) * math.sin(4 * phi)
        pitch = math.radians(-12.0 + 6.0 * math.sin(3 * phi))
        return centre, yaw, pitch

    def query_at(loop: int, u: float, k: float, rng: Rng, spread: float) -> tuple[np.ndarray, float, float]:
        """The query walk: a small loop about the room's middle (radius 3-8 % of the room's sides) at
        1.75-2.15 m; ``spread`` widens a random departure (radius up to 20 % of the sides, height
        +-0.5 m)."""
        phi = 2 * math.pi * u + (0.35 if loop == 1 else 1.05)
        r = 0.055 + 0.025 * math.sin(2 * phi + 0.4 * loop) + 0.14 * spread * float(rng.uniform(-1, 1))
        height = 1.95 + 0.2 * math.sin(3 * phi + 1.0) + 0.5 * spread * float(rng.uniform(-1, 1))
        centre = np.array([Rx / 2 + r * Rx * math.cos(phi), Ry / 2 + r * Ry * math.sin(phi), height])
        yaw = phi + math.pi + math.radians(35) * math.sin(3 * phi + 0.8)
        pitch = math.radians(-10.0 - 12.0 * (height - 1.45) + 4.0 * math.sin(5 * phi))
        return centre, yaw, pitch

    return _walks(rng, cfg, at, query_at)


def distance_to_path(point: np.ndarray, walks: list[np.ndarray]) -> float:
    """Least distance (metres) from ``point`` to the polylines through each walk's centres (k x 3)."""
    best = math.inf
    for centres in walks:
        if len(centres) == 1:
            best = min(best, float(np.linalg.norm(point - centres[0])))
            continue
        a, b = centres[:-1], centres[1:]
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", point - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1)
        best = min(best, float(np.linalg.norm(a + t[:, None] * ab - point, axis=1).min()))
    return best


def _walks(rng: Rng, cfg: SyntheticConfig, at: MappingAt, query_at: QueryAt) -> tuple[list[Shot], list[Shot]]:
    """Mapping frames evenly spaced on two walks (side/loop 1, then -1); query frames evenly spaced
    (with a random phase each) along a query walk beside each, every one placed where its centre lies
    ``query_off_path_m`` from the mapping path: the walk's plan first, then wider random departures."""
    dt = cfg.frame_interval_s
    mapping: list[Shot] = []
    walks: list[np.ndarray] = []
    counts = _split_counts(cfg.n_mapping)
    k = 0
    for side, n in zip((1, -1), counts, strict=True):
        centres = []
        for i in range(n):
            centre, yaw, pitch = at(side, (i + 0.5) / n, float(k))
            roll = math.radians(float(rng.uniform(-2.0, 2.0)))
            mapping.append(Shot(pose(centre, yaw, pitch, roll), k * dt))
            centres.append(centre)
            k += 1
        if centres:
            walks.append(np.stack(centres))
    lo, hi = cfg.query_off_path_m
    jitter = math.radians(cfg.query_rotation_deg)
    queries: list[Shot] = []
    t0 = (cfg.n_mapping + 600) * dt  # a later visit: people and cars are elsewhere
    j = 0
    for side, nq in zip((1, -1), query_walk_counts(cfg.n_query), strict=True):  # the queries' two sequences
        for q in range(nq):
            u = (q + float(rng.uniform(0.2, 0.8))) / nq
            for attempt in range(PLACEMENT_TRIES):
                centre, yaw, pitch = query_at(side, u, float(j), rng, attempt / PLACEMENT_TRIES)
                if lo <= distance_to_path(centre, walks) <= hi:
                    break
            else:
                raise ScrbenchError(f"synthetic scene: no place for query {j} within {lo}-{hi} m of the mapping path "
                                    f"(query_off_path_m); widen it or change the scene's size")
            yaw += jitter * float(rng.uniform(-1, 1))
            pitch += jitter / 2 * float(rng.uniform(-1, 1))
            roll = math.radians(float(rng.uniform(-2.0, 2.0)))
            queries.append(Shot(pose(centre, yaw, pitch, roll), t0 + j * 3 * dt))
            j += 1
    return mapping, queries


TRAJECTORIES = {"outdoor": outdoor, "indoor": indoor}
