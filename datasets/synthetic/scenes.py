"""The two procedural scenes: a street (outdoor) and a furnished room (indoor), as static quads, moving
boxes, a sky and per-split lighting. World frame: metres, z up, ground at z = 0.

Outdoor: a street along x of ``street_length`` metres (buildings continue 6 m past both ends and close
them), facades ``street_width`` apart with random setbacks, alleys, sidewalks, a road with markings,
street lamps; pedestrians walk the sidewalks and cars drive the lanes. Same light for both splits.
Indoor: a box room with texture-less painted walls and ceiling, a plank floor, rugs, posters, a door
and furniture (textured), people and carts moving about, and a lighting change for the query split
(other window-light direction, lamp moved, global gain and colour tint).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from scrbench.datasets.labels import Label
from scrbench.datasets.synthetic import textures as tx
from scrbench.datasets.synthetic.config import SyntheticConfig
from scrbench.datasets.synthetic.geometry import Quad, Texture, box_quads, floor_quad, wall_quad

Rng = np.random.Generator


@dataclass(frozen=True)
class Lighting:
    """Lambertian light: ambient + a directional light + an optional point lamp with falloff, then a
    global gain and colour tint (a camera's exposure and white balance)."""

    ambient: float
    sun_dir: tuple[float, float, float]      # unit vector towards the light
    sun: float
    lamp_pos: tuple[float, float, float] | None = None
    lamp: float = 0.0
    lamp_range: float = 3.0
    gain: float = 1.0
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def shade(self, normal: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Irradiance factor (N,) for surface points (N, 3) with one normal."""
        out = np.full(points.shape[0], self.ambient + self.sun * max(0.0, float(normal @ self.sun_dir)))
        if self.lamp_pos is not None and self.lamp > 0:
            to_lamp = np.asarray(self.lamp_pos) - points
            dist = np.linalg.norm(to_lamp, axis=1)
            cos = np.maximum(0.0, to_lamp @ normal / np.maximum(dist, 1e-6))
            out += self.lamp * cos / (1.0 + (dist / self.lamp_range) ** 2)
        return out

    def to_json(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


@dataclass(eq=False)
class Mover:
    """A textured box that moves with time: along a line that wraps around (``line``: sidewalks,
    lanes) or on a Lissajous curve (``lissajous``: about a room). ``params`` hold the path."""

    size: tuple[float, float, float]
    textures: dict[str, Texture]
    path: str
    params: dict[str, float]
    clearance: float
    z0: float = 0.0             # height of the surface it moves on

    def place(self, time: float) -> tuple[float, float, float]:
        """(x, y, yaw) at ``time`` seconds."""
        p = self.params
        if self.path == "line":
            span = p["s_max"] - p["s_min"]
            s = p["s_min"] + (p["s0"] + p["speed"] * time) % span
            sway = p.get("sway", 0.0) * math.sin(time * p.get("sway_freq", 1.0) + p["s0"])
            yaw = p["yaw"]
            return (p["x0"] + s * math.cos(yaw) - sway * math.sin(yaw),
                    p["y0"] + s * math.sin(yaw) + sway * math.cos(yaw), yaw)
        x = p["cx"] + p["ax"] * math.sin(p["wx"] * time + p["px"])
        y = p["cy"] + p["ay"] * math.sin(p["wy"] * time + p["py"])
        vx = p["ax"] * p["wx"] * math.cos(p["wx"] * time + p["px"])
        vy = p["ay"] * p["wy"] * math.cos(p["wy"] * time + p["py"])
        return x, y, math.atan2(vy, vx)

    def quads(self, time: float, camera: np.ndarray) -> list[Quad]:
        """The box's faces at ``time``; if the camera would stand inside or right next to it, the mover
        is taken further along its path (as a walker would step around a photographer)."""
        for k in range(40):
            x, y, yaw = self.place(time + k * 1.7)
            if math.hypot(x - camera[0], y - camera[1]) > self.clearance:
                break
        return box_quads(np.array([x, y, self.z0]), self.size, yaw, self.textures, Label.DYNAMIC)


@dataclass(eq=False)
class Sky:
    """A sky gradient with clouds, looked up by view direction (infinitely far: label SKY, no depth)."""

    horizon: np.ndarray
    zenith: np.ndarray
    clouds: Texture

    def colour(self, dirs: np.ndarray) -> np.ndarray:
        n = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
        elev = np.arcsin(np.clip(n[:, 2], -1, 1))
        t = np.sqrt(np.clip(elev / (math.pi / 2), 0, 1))[:, None]
        base = self.horizon * (1 - t) + self.zenith * t
        h, w = self.clouds.shape
        x = (np.arctan2(n[:, 1], n[:, 0]) / (2 * math.pi) + 0.5) * (w - 1)
        y = (1 - np.clip(elev, 0, None) / (math.pi / 2)) * (h - 1)
        c = self.clouds.sample(x, y, np.ones_like(x))[:, :1]
        cover = np.clip((c - 0.5) * 2.5, 0, 1)
        return (base * (1 - cover) + np.float32(0.95) * cover).astype(np.float32)


@dataclass(eq=False)
class SceneModel:
    kind: str
    static: list[Quad]
    movers: list[Mover]
    lighting: dict[str, Lighting]           # "mapping" and "query"
    sky: Sky | None = None
    info: dict = field(default_factory=dict)  # sizes etc., written to scene.json

    def quads_at(self, time: float, camera: np.ndarray) -> list[Quad]:
        out = list(self.static)
        for m in self.movers:
            out.extend(m.quads(time, camera))
        return out


def _tex(img: np.ndarray) -> Texture:
    return Texture(img)


def _facing(p0: np.ndarray, p1: np.ndarray, towards: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Order a wall's end points so that its front side faces the point ``towards`` (x, y)."""
    d = p1 - p0
    normal = np.array([d[1], -d[0]])  # the front normal of wall_quad(p0, p1): (-z) x d
    return (p0, p1) if normal @ (towards - p0) > 0 else (p1, p0)


# --------------------------------------------------------------------------- outdoor


def build_outdoor(rng: Rng, cfg: SyntheticConfig) -> SceneModel:
    L, W, sw, texel = cfg.street_length, cfg.street_width, cfg.sidewalk_width, cfg.texel_m
    x_start, x_end = -6.0, L + 6.0
    back = W / 2 + 8.0        # where buildings end and alleys are closed, |y|
    curb_h = 0.15
    road_half = W / 2 - sw
    quads: list[Quad] = []
    gtex = 1.2 * texel        # the ground is seen at grazing angles; finer texels would only alias

    road = _tex(tx.asphalt(rng, x_end - x_start, 2 * road_half, gtex))
    quads.append(floor_quad(x_start, -road_half, x_end, road_half, 0.0, road, Label.TEXTURED))
    for side in (1, -1):
        img = tx.pavement(rng, x_end - x_start, back - road_half, gtex)
        if side == 1:  # the curb band (texture row 0) must lie along the road
            img = img[::-1].copy()
            y0, y1 = road_half, back
        else:
            y0, y1 = -back, -road_half
        quads.append(floor_quad(x_start, y0, x_end, y1, curb_h, _tex(img), Label.TEXTURED))
        curb = _tex(tx.noisy_colour(rng, tx.texels(x_end - x_start, gtex), 8, tx.hsv(0, 0, 0.6), 0.15))
        p0, p1 = _facing(np.array([x_start, side * road_half]), np.array([x_end, side * road_half]),
                         np.array([0.0, 0.0]))
        quads.append(wall_quad(p0, p1, 0.0, curb_h, curb, Label.TEXTURED))

    # buildings along both sides: front facades with setbacks, side walls, alleys closed at the back
    n_buildings = 0
    for side in (1, -1):
        x = x_start
        while x < x_end - 0.5:
            width = min(float(rng.uniform(*cfg.building_width)), x_end - x)
            if x_end - x - width < 3.0:
                width = x_end - x
            if 2.0 < x < L - 2.0 and rng.random() < 0.12:  # an alley, closed by a building behind it
                gap = float(rng.uniform(1.5, 3.0))
                y_back = side * back
                p0, p1 = _facing(np.array([x, y_back]), np.array([x + gap, y_back]), np.array([x, 0.0]))
                tex = _tex(tx.facade(rng, gap, 10.0, texel))
                quads.append(wall_quad(p0, p1, curb_h, 10.0, tex, Label.TEXTURED))
                x += gap
                continue
            height = float(rng.uniform(*cfg.building_height))
            yf = side * (W / 2 + float(rng.uniform(0.0, 1.0)))
            p0, p1 = _facing(np.array([x, yf]), np.array([x + width, yf]), np.array([x + width / 2, 0.0]))
            quads.append(wall_quad(p0, p1, curb_h, height, _tex(tx.facade(rng, width, height - curb_h, texel)),
                                   Label.TEXTURED))
            for xs, out in ((x, -1.0), (x + width, 1.0)):  # side walls, facing out of the building
                img, plain = tx.side_wall(rng, back - abs(yf), height - curb_h, texel)
                p0, p1 = _facing(np.array([xs, yf]), np.array([xs, side * back]), np.array([xs + out, yf]))
                quads.append(wall_quad(p0, p1, curb_h, height, _tex(img),
                                       Label.TEXTURELESS if plain else Label.TEXTURED))
            n_buildings += 1
            x += width
    for xe, inward in ((x_start, 1.0), (x_end, -1.0)):  # buildings closing both ends of the street
        height = float(rng.uniform(8.0, 16.0))
        p0, p1 = _facing(np.array([xe, -back]), np.array([xe, back]), np.array([xe + inward, 0.0]))
        quads.append(wall_quad(p0, p1, 0.0, height, _tex(tx.facade(rng, 2 * back, height, texel)), Label.TEXTURED))

    # street lamps along the curbs
    metal = {"default": _tex(tx.noisy_colour(rng, 8, 64, tx.hsv(0.55, 0.1, 0.25), 0.2))}
    for side in (1, -1):
        x = float(rng.uniform(2.0, 8.0))
        while x < L:
            quads += box_quads(np.array([x, side * (road_half + 0.35), curb_h]), (0.14, 0.14, 4.2), 0.0, metal,
                               Label.TEXTURED)
            x += float(rng.uniform(10.0, 15.0))

    movers: list[Mover] = []
    walk_y = W / 2 - sw / 2
    for _ in range(cfg.n_pedestrians):
        side = 1 if rng.random() < 0.5 else -1
        height = float(rng.uniform(1.55, 1.9))
        wrap = _tex(tx.clothing(rng, 1.0, height, 0.02))
        top = _tex(tx.noisy_colour(rng, 8, 8, tx.hsv(0.08, 0.5, rng.uniform(0.05, 0.5))))
        direction = 1 if rng.random() < 0.5 else -1
        movers.append(Mover(
            size=(0.3, 0.5, height), textures={"default": wrap, "top": top}, path="line", clearance=1.2, z0=curb_h,
            params={"x0": 0.0 if direction > 0 else L, "y0": side * walk_y + float(rng.uniform(-0.6, 0.6)),
                    "yaw": 0.0 if direction > 0 else math.pi, "speed": float(rng.uniform(0.9, 1.6)),
                    "s0": float(rng.uniform(0, L + 6)), "s_min": -3.0, "s_max": L + 3.0,
                    "sway": 0.05, "sway_freq": 2.5}))
    lanes = [(-road_half / 2, 0.0), (road_half / 2, math.pi)]  # right-hand traffic
    per_lane = [cfg.n_cars // 2 + cfg.n_cars % 2, cfg.n_cars // 2]
    for (lane_y, yaw), n in zip(lanes, per_lane, strict=True):
        speed = float(rng.uniform(4.0, 8.0))
        span = x_end - x_start
        for k in range(n):
            body = tx.hsv(rng.random(), rng.uniform(0.0, 0.9), rng.uniform(0.2, 0.95))
            length, width, height = float(rng.uniform(3.8, 4.6)), float(rng.uniform(1.7, 1.9)), float(
                rng.uniform(1.4, 1.6))
            textures = {
                "side": _tex(tx.car_side(rng, length, height, 0.02, body)),
                "front": _tex(tx.car_end(rng, width, height, 0.02, body, front=True)),
                "back": _tex(tx.car_end(rng, width, height, 0.02, body, front=False)),
                "default": _tex(tx.noisy_colour(rng, 40, 20, body * 0.9, 0.05)),
            }
            movers.append(Mover(
                size=(length, width, height), textures=textures, path="line", clearance=length,
                params={"x0": x_start if yaw == 0.0 else x_end, "y0": lane_y, "yaw": yaw, "speed": speed,
                        "s0": (k + float(rng.uniform(0.0, 0.5))) * span / max(n, 1), "s_min": 0.0, "s_max": span}))

    sun_az, sun_el = rng.uniform(0, 2 * math.pi), rng.uniform(math.radians(35), math.radians(60))
    sun = (math.cos(sun_el) * math.cos(sun_az), math.cos(sun_el) * math.sin(sun_az), math.sin(sun_el))
    light = Lighting(ambient=0.6, sun_dir=sun, sun=0.55)
    clouds = tx.fractal_noise(rng, 128, 512, cell=64, octaves=5) * 0.25 + 0.5
    sky = Sky(horizon=np.array([0.82, 0.87, 0.93], np.float32), zenith=np.array([0.35, 0.55, 0.85], np.float32),
              clouds=Texture(np.repeat(clouds[..., None], 3, 2)))
    info = {"street_length_m": L, "street_width_m": W, "sidewalk_width_m": sw, "buildings": n_buildings,
            "pedestrians": cfg.n_pedestrians, "cars": cfg.n_cars}
    return SceneModel("outdoor", quads, movers, {"mapping": light, "query": light}, sky, info)


# --------------------------------------------------------------------------- indoor


def build_indoor(rng: Rng, cfg: SyntheticConfig) -> SceneModel:
    Rx, Ry, Rz = cfg.room_size
    texel = cfg.texel_m * 0.6    # a room is seen from 1-5 m: finer texture than the street
    centre = np.array([Rx / 2, Ry / 2])
    corners = [np.array(c, float) for c in ((0, 0), (Rx, 0), (Rx, Ry), (0, Ry))]
    quads: list[Quad] = []
    paint = tx.hsv(rng.uniform(0.05, 0.6), rng.uniform(0.03, 0.15), rng.uniform(0.75, 0.92))
    walls = []
    for k in range(4):
        p0, p1 = _facing(corners[k], corners[(k + 1) % 4], centre)
        length = float(np.linalg.norm(p1 - p0))
        colour = tx.jitter_colour(rng, paint, 0.03)
        quads.append(wall_quad(p0, p1, 0.0, Rz, _tex(tx.flat(rng, 32, 32, colour)), Label.TEXTURELESS))
        walls.append((p0, p1, length))
    quads.append(floor_quad(0, 0, Rx, Ry, 0.0, _tex(tx.wood(rng, Rx, Ry, texel * 1.5, planks=True)), Label.TEXTURED))
    quads.append(floor_quad(0, 0, Rx, Ry, Rz, _tex(tx.flat(rng, 32, 32, tx.hsv(0.1, 0.02, 0.93))),
                            Label.TEXTURELESS, up=False))
    skirting = _tex(tx.flat(rng, 16, 4, tx.hsv(0.1, 0.03, 0.97)))

    # furniture against the walls, posters and a door in the free stretches
    # occupied stretches per wall: "low" (furniture, door) and "high" (posters, tall furniture, door);
    # a poster may hang above a cabinet but not across a bookshelf
    used: dict[str, list[list[Any]]] = {"low": [[] for _ in walls], "high": [[] for _ in walls]}

    def place_on_wall(width: float, levels: tuple[str, ...], tries: int = 40) -> tuple[int, float] | None:
        for _ in range(tries):
            w = int(rng.integers(0, 4))
            length = walls[w][2]
            if width > length - 0.4:
                continue
            s = float(rng.uniform(0.2, length - 0.2 - width))
            if all(s + width < a - 0.1 or s > b + 0.1 for lv in levels for a, b in used[lv][w]):
                for lv in levels:
                    used[lv][w].append((s, s + width))
                return w, s
        return None

    def on_wall(w: int, s: float, offset: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p0, p1, length = walls[w]
        d = (p1 - p0) / length
        inward = np.array([-d[1], d[0]])
        if inward @ (centre - p0) < 0:
            inward = -inward
        return p0 + d * s + inward * offset, d, inward

    kinds = ["bookshelf", "cabinet", "sofa", "desk", "shelf"]
    for i in range(cfg.n_furniture):
        kind = kinds[i % len(kinds)] if i < len(kinds) else kinds[int(rng.integers(0, len(kinds)))]
        width, depth, height = {
            "bookshelf": (rng.uniform(0.9, 1.6), 0.35, rng.uniform(1.6, 2.1)),
            "cabinet": (rng.uniform(0.8, 1.4), 0.45, rng.uniform(0.8, 1.1)),
            "sofa": (rng.uniform(1.6, 2.2), 0.85, 0.8),
            "desk": (rng.uniform(1.0, 1.5), 0.6, 0.75),
            "shelf": (rng.uniform(0.6, 1.0), 0.3, rng.uniform(1.0, 1.4)),
        }[kind]
        spot = place_on_wall(float(width), ("low", "high") if height > 1.2 else ("low",))
        if spot is None:
            continue
        w, s = spot
        base, d, inward = on_wall(w, s + width / 2, depth / 2 + 0.01)
        front = {"bookshelf": tx.bookshelf, "shelf": tx.bookshelf, "sofa": tx.fabric}.get(kind, tx.wood)
        body = tx.fabric if kind == "sofa" else tx.wood
        textures = {"front": _tex(front(rng, float(width), float(height), texel)),
                    "default": _tex(body(rng, float(depth), float(height), texel)),
                    "top": _tex(body(rng, float(depth), float(width), texel))}
        yaw = math.atan2(inward[1], inward[0])
        quads += box_quads(np.array([base[0], base[1], 0.0]), (depth, float(width), float(height)), yaw, textures,
                           Label.TEXTURED, faces=("front", "left", "right", "top"))
    if cfg.n_furniture > 0:  # a low table in the middle, below the cameras' eye level
        textures = {"default": _tex(tx.wood(rng, 1.0, 0.45, texel)), "top": _tex(tx.wood(rng, 1.1, 0.7, texel))}
        quads += box_quads(np.array([centre[0], centre[1], 0.0]), (1.1, 0.7, 0.45), float(rng.uniform(0, math.pi)),
                           textures, Label.TEXTURED)

    door = place_on_wall(0.9, ("low", "high"))
    if door is not None:
        p, d, _ = on_wall(*door, 0.01)
        img = tx.wood(rng, 0.9, 2.05, texel)
        h, w = img.shape[:2]
        for y0, y1 in ((0.08, 0.45), (0.55, 0.92)):
            img[int(h * y0):int(h * y1), int(w * 0.15):int(w * 0.85)] *= 0.85
        quads.append(wall_quad(p, p + d * 0.9, 0.0, 2.05, _tex(img), Label.TEXTURED))
    for _ in range(cfg.n_posters):
        width, height = float(rng.uniform(0.5, 1.4)), float(rng.uniform(0.4, 1.0))
        spot = place_on_wall(width, ("high",))
        if spot is None:
            continue
        p, d, _ = on_wall(*spot, 0.01)
        z_mid = float(rng.uniform(max(1.25, 1.15 + height / 2), min(2.0, Rz - 0.1 - height / 2)))
        quads.append(wall_quad(p, p + d * width, z_mid - height / 2, z_mid + height / 2,
                               _tex(tx.poster(rng, width, height, texel)), Label.TEXTURED))
    for p0, p1, length in walls:  # skirting boards (over furniture gaps too: they are cheap)
        d = (p1 - p0) / length
        inward = np.array([-d[1], d[0]])
        if inward @ (centre - p0) < 0:
            inward = -inward
        quads.append(wall_quad(p0 + inward * 0.005, p1 + inward * 0.005, 0.0, 0.08, skirting, Label.TEXTURELESS))
    for k in range(cfg.n_rugs):
        rw, rh = float(rng.uniform(1.2, 2.4)), float(rng.uniform(0.8, 1.6))
        x0 = float(rng.uniform(0.3, max(0.31, Rx - 0.3 - rw)))
        y0 = float(rng.uniform(0.3, max(0.31, Ry - 0.3 - rh)))
        quads.append(floor_quad(x0, y0, x0 + rw, y0 + rh, 0.004 * (k + 1), _tex(tx.rug(rng, rw, rh, texel * 1.5)),
                                Label.TEXTURED))
    lamp = _tex(tx.flat(rng, 8, 8, np.array([1.0, 0.98, 0.9], np.float32)))
    quads.append(floor_quad(centre[0] - 0.25, centre[1] - 0.25, centre[0] + 0.25, centre[1] + 0.25, Rz - 0.01, lamp,
                            Label.TEXTURELESS, up=False))

    movers: list[Mover] = []
    for i in range(cfg.n_movers):
        if i % 2 == 0:
            height = float(rng.uniform(1.55, 1.85))
            size = (0.3, 0.48, height)
            textures = {"default": _tex(tx.clothing(rng, 1.0, height, 0.015)),
                        "top": _tex(tx.noisy_colour(rng, 8, 8, tx.hsv(0.08, 0.5, 0.3)))}
        else:
            size = (float(rng.uniform(0.4, 0.7)), float(rng.uniform(0.4, 0.6)), float(rng.uniform(0.3, 0.9)))
            img = tx.noisy_colour(rng, 48, 48, tx.hsv(rng.random(), rng.uniform(0.5, 1), rng.uniform(0.4, 0.9)))
            tx.random_blobs(img, rng, (4, 4, 44, 44), 5)
            textures = {"default": _tex(img)}
        mx, my = 0.9, 0.9
        movers.append(Mover(size=size, textures=textures, path="lissajous", clearance=1.0, params={
            "cx": Rx / 2, "cy": Ry / 2, "ax": Rx / 2 - mx, "ay": Ry / 2 - my,
            "wx": float(rng.uniform(0.25, 0.45)), "wy": float(rng.uniform(0.25, 0.45)),
            "px": float(rng.uniform(0, 2 * math.pi)), "py": float(rng.uniform(0, 2 * math.pi))}))

    def window_light(az: float, el: float) -> tuple[float, float, float]:
        return (math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el))

    az = float(rng.uniform(0, 2 * math.pi))
    mapping = Lighting(ambient=0.5, sun_dir=window_light(az, math.radians(30)), sun=0.3,
                       lamp_pos=(Rx / 2, Ry / 2, Rz - 0.3), lamp=0.45, lamp_range=3.0)
    corner = corners[int(rng.integers(0, 4))] * 0.85 + centre * 0.15
    query = Lighting(ambient=0.42, sun_dir=window_light(az + math.radians(rng.uniform(120, 240)), math.radians(55)),
                     sun=0.25, lamp_pos=(float(corner[0]), float(corner[1]), 1.6), lamp=0.7, lamp_range=2.5,
                     gain=cfg.query_gain, tint=cast("tuple[float, float, float]", tuple(cfg.query_tint)))
    info = {"room_size_m": list(cfg.room_size), "posters": cfg.n_posters, "rugs": cfg.n_rugs,
            "furniture": cfg.n_furniture, "movers": cfg.n_movers}
    return SceneModel("indoor", quads, movers, {"mapping": mapping, "query": query}, None, info)


BUILDERS = {"outdoor": build_outdoor, "indoor": build_indoor}
