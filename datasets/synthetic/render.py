"""Render one view of a scene model: RGB (8-bit), z-depth (metres, 0 = none) and per-pixel labels.

Shading is Lambertian per pixel (``Lighting``), textures are sampled bilinearly from the mip level
that matches the pixel footprint, the sky is looked up by ray direction. A mild Gaussian blur and
sensor noise make the images less perfectly clean; depth and labels are left exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from scrbench.datasets.labels import Label
from scrbench.datasets.synthetic.config import SyntheticConfig
from scrbench.datasets.synthetic.geometry import camera_rays, cast
from scrbench.datasets.synthetic.scenes import SceneModel

#: Depth PNGs hold millimetres in 16 bits; farther hits are stored as "no depth" (0) rather than clipped.
MAX_DEPTH_M = 65.0


@dataclass
class View:
    rgb: np.ndarray       # (H, W, 3) uint8
    depth: np.ndarray     # (H, W) float32 metres along the optical axis; 0 where nothing was hit
    labels: np.ndarray    # (H, W) uint8 values of datasets.labels.Label


def intrinsics(cfg: SyntheticConfig) -> np.ndarray:
    f = cfg.focal_px
    return np.array([[f, 0.0, cfg.width / 2], [0.0, f, cfg.height / 2], [0.0, 0.0, 1.0]])


def render_view(model: SceneModel, K: np.ndarray, cam_to_world: np.ndarray, width: int, height: int,
                time: float, split: str, rng: np.random.Generator | None = None,
                cfg: SyntheticConfig | None = None) -> View:
    """Ray-cast the scene at ``time`` under the ``split``'s lighting. With ``rng`` the sensor effects of
    ``cfg`` (exposure jitter, blur, noise) are applied; without, the image is the clean rendering."""
    cfg = cfg or SyntheticConfig()
    light = model.lighting[split]
    rays = camera_rays(K, cam_to_world, width, height)
    quads = model.quads_at(time, cam_to_world[:3, 3])
    hits = cast(quads, K, cam_to_world, width, height, rays)

    n = width * height
    flat_rays = rays.reshape(n, 3)
    index = hits.index.ravel()
    depth = hits.depth.ravel()
    colour = np.zeros((n, 3), np.float32)
    labels = np.full(n, int(Label.SKY), np.uint8)
    focal = float(K[0, 0])

    order = np.argsort(index, kind="stable")
    ids, starts = np.unique(index[order], return_index=True)
    ends = np.append(starts[1:], n)
    centre = cam_to_world[:3, 3]
    for qid, s, e in zip(ids, starts, ends, strict=True):
        pix = order[s:e]
        if qid < 0:
            if model.sky is not None:
                colour[pix] = model.sky.colour(flat_rays[pix])
            continue
        quad = quads[qid]
        d = flat_rays[pix]
        t = depth[pix]
        a, b = hits.a.ravel()[pix], hits.b.ravel()[pix]
        x, y = quad.texel_coords(a, b)
        cos = np.abs(d @ quad.normal) / np.linalg.norm(d, axis=1)
        footprint = t / (focal * quad.texel_size() * np.maximum(cos, 0.2))
        albedo = quad.texture.sample(x, y, footprint)
        points = centre + t[:, None] * d
        colour[pix] = albedo * light.shade(quad.normal, points)[:, None].astype(np.float32)
        labels[pix] = int(quad.label)

    colour *= np.float32(light.gain) * np.asarray(light.tint, np.float32)
    img: np.ndarray = colour.reshape(height, width, 3)
    if rng is not None:
        img = img * np.float32(1.0 + rng.uniform(-cfg.exposure_jitter, cfg.exposure_jitter))
        if cfg.blur_sigma_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), cfg.blur_sigma_px)
        if cfg.noise_sigma > 0:
            img = img + rng.standard_normal(img.shape).astype(np.float32) * np.float32(cfg.noise_sigma / 255.0)
    rgb = (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)

    z = hits.depth.astype(np.float32)
    z[~np.isfinite(z) | (z > MAX_DEPTH_M)] = 0.0
    return View(rgb=rgb, depth=z, labels=labels.reshape(height, width))
