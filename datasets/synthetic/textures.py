"""Procedural textures (RGB float32 in [0, 1], row 0 = top) for the synthetic scenes.

Scene coordinate regression needs appearance that is unique across a scene: a texture that repeats
exactly makes two places indistinguishable. So every texture here is built from non-periodic
multi-octave noise plus structure drawn with per-element random variation (windows, bricks, tiles,
books, posters with random shapes and text). Nothing is downloaded; everything comes from the seed.

Sizes are given in metres and converted with the texel size (metres per texture sample).
"""

from __future__ import annotations

import colorsys
import math
import string

import cv2
import numpy as np

Rng = np.random.Generator

#: Amplitude of the "tiny noise" of texture-less surfaces (fraction of full scale, 1 level in 8 bits).
TEXTURELESS_NOISE = 1.0 / 255.0


def texels(metres: float, texel: float) -> int:
    return max(1, round(metres / texel))


def fractal_noise(rng: Rng, h: int, w: int, cell: float, octaves: int = 4, persistence: float = 0.55,
                  aspect: float = 1.0) -> np.ndarray:
    """Sum of smoothly interpolated random grids, coarsest cell ``cell`` texels, normalised to unit std.

    Each octave is an upsampled random grid (never tiled), so the result does not repeat anywhere.
    ``aspect`` > 1 stretches features vertically (streaks, wood grain when transposed).
    """
    out = np.zeros((h, w), np.float32)
    amp = 1.0
    for _ in range(octaves):
        cw = max(cell, 1.0)
        ch = max(cell * aspect, 1.0)
        gh, gw = math.ceil(h / ch) + 3, math.ceil(w / cw) + 3
        grid = rng.standard_normal((gh, gw)).astype(np.float32)
        up = cv2.resize(grid, (int(gw * cw), int(gh * ch)), interpolation=cv2.INTER_CUBIC)
        oy = int(rng.integers(0, max(1, up.shape[0] - h)))
        ox = int(rng.integers(0, max(1, up.shape[1] - w)))
        out += amp * up[oy:oy + h, ox:ox + w]
        amp *= persistence
        cell /= 2.0
    std = float(out.std())
    return out / std if std > 0 else out


def hsv(h: float, s: float, v: float) -> np.ndarray:
    return np.array(colorsys.hsv_to_rgb(h % 1.0, min(max(s, 0.0), 1.0), min(max(v, 0.0), 1.0)), np.float32)


def jitter_colour(rng: Rng, colour: np.ndarray, amount: float) -> np.ndarray:
    return np.clip(colour * (1.0 + rng.uniform(-amount, amount, 3)), 0.0, 1.0).astype(np.float32)


def flat(rng: Rng, h: int, w: int, colour: np.ndarray) -> np.ndarray:
    """A texture-less surface: one colour and only tiny noise (labelled TEXTURELESS)."""
    img = np.empty((h, w, 3), np.float32)
    img[:] = colour
    img += TEXTURELESS_NOISE * rng.uniform(-1.0, 1.0, (h, w, 1)).astype(np.float32)
    return np.clip(img, 0.0, 1.0)


def modulate(img: np.ndarray, noise: np.ndarray, amount: float) -> np.ndarray:
    return img * (1.0 + amount * noise[..., None])


def random_text(rng: Rng, n: int) -> str:
    letters = string.ascii_uppercase + string.digits
    return "".join(letters[int(i)] for i in rng.integers(0, len(letters), n))


def put_text(img: np.ndarray, rng: Rng, x0: int, y0: int, x1: int, y1: int, colour: np.ndarray) -> None:
    """Random letters fitted into the box (x0, y0)-(x1, y1); text makes signs and posters unique."""
    bh, bw = y1 - y0, x1 - x0
    if bh < 6 or bw < 10:
        return
    font = int(rng.choice([cv2.FONT_HERSHEY_SIMPLEX, cv2.FONT_HERSHEY_DUPLEX, cv2.FONT_HERSHEY_TRIPLEX]))
    scale = bh / 34.0
    thickness = max(1, round(bh / 14))
    text = random_text(rng, int(rng.integers(3, 10)))
    (tw, th), _ = cv2.getTextSize(text, font, scale, thickness)
    if tw > bw:
        scale *= bw / tw
        (tw, th), _ = cv2.getTextSize(text, font, scale, thickness)
    org = (max(0, (bw - tw) // 2), (bh + th) // 2)
    # OpenCV draws text on 8-bit images only: draw a coverage mask, then blend the colour in.
    mask = np.zeros((bh, bw), np.uint8)
    cv2.putText(mask, text, org, font, scale, 255, thickness, cv2.LINE_AA)
    alpha = (mask.astype(np.float32) / 255.0)[..., None]
    region = img[y0:y1, x0:x1]
    region[:] = region * (1 - alpha) + np.asarray(colour, np.float32) * alpha


def random_blobs(img: np.ndarray, rng: Rng, box: tuple[int, int, int, int], n: int) -> None:
    """Random filled ellipses, rectangles and strokes (graffiti, poster art)."""
    x0, y0, x1, y1 = box
    if x1 - x0 < 4 or y1 - y0 < 4:
        return
    for _ in range(n):
        colour = tuple(float(c) for c in hsv(rng.random(), rng.uniform(0.4, 1.0), rng.uniform(0.2, 1.0)))
        cx, cy = int(rng.integers(x0, x1)), int(rng.integers(y0, y1))
        size = max(2, int(rng.uniform(0.05, 0.35) * min(x1 - x0, y1 - y0)))
        kind = rng.integers(0, 3)
        if kind == 0:
            cv2.ellipse(img, (cx, cy), (size, max(1, int(size * rng.uniform(0.3, 1.0)))),
                        float(rng.uniform(0, 180)), 0, 360, colour, -1, cv2.LINE_AA)
        elif kind == 1:
            cv2.rectangle(img, (cx - size, cy - size // 2), (cx + size, cy + size // 2), colour, -1)
        else:
            pts = np.stack([rng.integers(x0, x1, 5), rng.integers(y0, y1, 5)], 1).astype(np.int32)
            cv2.polylines(img, [pts], False, colour, max(1, size // 6), cv2.LINE_AA)


# --------------------------------------------------------------------------- outdoor


def facade(rng: Rng, width_m: float, height_m: float, texel: float) -> np.ndarray:
    """A building front: plaster, brick or stone, floors of windows that each differ, a ground floor
    with shop windows, signs with random text, doors, posters/graffiti, weathering streaks."""
    w, h = texels(width_m, texel), texels(height_m, texel)
    material = rng.choice(["plaster", "brick", "stone"], p=[0.4, 0.35, 0.25])
    if material == "brick":
        base = hsv(rng.uniform(0.0, 0.08), rng.uniform(0.45, 0.75), rng.uniform(0.45, 0.7))
    elif material == "stone":
        base = hsv(rng.uniform(0.08, 0.14), rng.uniform(0.05, 0.25), rng.uniform(0.55, 0.8))
    else:
        base = hsv(rng.uniform(0.0, 0.6), rng.uniform(0.1, 0.45), rng.uniform(0.6, 0.9))
    img = np.empty((h, w, 3), np.float32)
    img[:] = base
    img = modulate(img, fractal_noise(rng, h, w, cell=texels(2.0, texel)), 0.08)
    img = modulate(img, fractal_noise(rng, h, w, cell=3, octaves=2), 0.05)

    if material in ("brick", "stone"):
        bw, bh = (0.25, 0.08) if material == "brick" else (rng.uniform(0.5, 0.8), rng.uniform(0.25, 0.4))
        bwp, bhp = max(2, texels(bw, texel)), max(2, texels(bh, texel))
        rows = h // bhp + 1
        cols = w // bwp + 2
        jitter = rng.uniform(0.82, 1.18, (rows, cols)).astype(np.float32)
        yy = np.arange(h) // bhp
        offset = (yy % 2) * (bwp // 2)
        xx = (np.arange(w)[None, :] + offset[:, None]) // bwp
        img *= jitter[yy[:, None], xx][..., None]
        mortar = ((np.arange(h) % bhp) == 0)[:, None] | (((np.arange(w)[None, :] + offset[:, None]) % bwp) == 0)
        img[mortar] = img[mortar] * 0.55 + 0.35 * np.float32(0.8)

    ground_h = rng.uniform(3.5, 4.5)
    floor_h = rng.uniform(2.9, 3.4)
    n_upper = max(0, int((height_m - ground_h - 0.8) // floor_h))
    win_w, win_h = rng.uniform(0.8, 1.4), rng.uniform(1.2, 1.8)
    gap = rng.uniform(0.7, 1.8)
    n_cols = max(1, int((width_m - 1.0) // (win_w + gap)))
    margin = (width_m - n_cols * win_w - (n_cols - 1) * gap) / 2
    frame_colour = rng.choice([hsv(0, 0, 0.95), hsv(0, 0, 0.15), hsv(0.08, 0.5, 0.35), hsv(0.55, 0.3, 0.4)])
    band_colour = jitter_colour(rng, base, 0.25)
    shutter_colour = hsv(rng.uniform(0, 1), rng.uniform(0.3, 0.8), rng.uniform(0.3, 0.7))

    def m2y(metres_from_ground: float) -> int:
        return int(np.clip(h - metres_from_ground / texel, 0, h))

    for floor in range(n_upper):
        bottom = ground_h + floor * floor_h
        if rng.random() < 0.6:  # cornice band between floors
            y0, y1 = m2y(bottom + rng.uniform(0.1, 0.3)), m2y(bottom)
            img[y0:y1] = band_colour * (1 + 0.05 * rng.standard_normal())
        sill = bottom + rng.uniform(0.8, 1.0)
        for c in range(n_cols):
            if rng.random() < 0.07:
                continue  # a blind spot where another building would have had a window
            x0m = margin + c * (win_w + gap) + rng.uniform(-0.04, 0.04)
            _window(img, rng, texel, int(x0m / texel), m2y(sill + win_h), int((x0m + win_w) / texel),
                    m2y(sill), jitter_colour(rng, frame_colour, 0.1), shutter_colour)

    # ground floor: shop windows, doors, a sign band with text
    gy0 = m2y(ground_h)
    sign_y0, sign_y1 = m2y(ground_h - 0.2), m2y(ground_h - 0.8)
    x = int(rng.uniform(0.3, 0.8) / texel)
    while x < w - int(0.8 / texel):
        kind = rng.choice(["shop", "door", "wall"], p=[0.5, 0.25, 0.25])
        seg = int(rng.uniform(1.0, 3.5 if kind == "shop" else 1.4) / texel)
        x1 = min(w - 2, x + seg)
        if kind == "shop":
            _window(img, rng, texel, x, m2y(ground_h - 1.0), x1, m2y(0.4), jitter_colour(rng, frame_colour, 0.2),
                    None)
            sign_colour = hsv(rng.random(), rng.uniform(0.3, 1.0), rng.uniform(0.15, 0.95))
            img[sign_y0:sign_y1, x:x1] = sign_colour
            text_colour = hsv(rng.random(), rng.uniform(0.0, 0.6), 1.0 - sign_colour.mean())
            put_text(img, rng, x, sign_y0, x1, sign_y1, text_colour)
        elif kind == "door":
            door = hsv(rng.uniform(0, 0.15), rng.uniform(0.2, 0.7), rng.uniform(0.15, 0.5))
            d0, d1 = m2y(rng.uniform(2.1, 2.5)), h
            img[d0:d1, x:x1] = door * (1 + 0.1 * fractal_noise(rng, d1 - d0, x1 - x, cell=8, octaves=3))[..., None]
            cv2.rectangle(img, (x + 2, d0 + 2), (x1 - 3, d1 - 3), tuple(float(c) * 0.6 for c in door), 1)
        elif rng.random() < 0.6:
            random_blobs(img, rng, (x, m2y(2.2), x1, m2y(0.2)), int(rng.integers(2, 8)))
        x = x1 + int(rng.uniform(0.2, 0.8) / texel)
    # plinth and weathering
    img[m2y(0.35):] *= 0.8
    streaks = fractal_noise(rng, h, w, cell=texels(0.4, texel), octaves=3, aspect=6.0)
    img = modulate(img, np.clip(streaks, -3, 0), 0.06)
    if rng.random() < 0.5:  # drainpipe
        px = int(rng.integers(2, max(3, w - 4)))
        img[:, px:px + max(1, texels(0.1, texel))] = hsv(0, 0, rng.uniform(0.2, 0.5))
    img[gy0:gy0 + 1] *= 0.7
    return np.clip(img, 0.0, 1.0)


def _window(img: np.ndarray, rng: Rng, texel: float, x0: int, y0: int, x1: int, y1: int,
            frame: np.ndarray, shutter: np.ndarray | None) -> None:
    """One window, its content drawn at random: glass with a reflection, curtains, blinds, shutters or
    a lit room, so that no two windows look alike."""
    if x1 - x0 < 3 or y1 - y0 < 3:
        return
    ft = max(1, texels(rng.uniform(0.05, 0.1), texel))
    img[y0:y1, x0:x1] = frame
    gy0, gy1, gx0, gx1 = y0 + ft, y1 - ft, x0 + ft, x1 - ft
    if gy1 - gy0 < 2 or gx1 - gx0 < 2:
        return
    gh, gw = gy1 - gy0, gx1 - gx0
    glass = hsv(rng.uniform(0.5, 0.65), rng.uniform(0.1, 0.4), rng.uniform(0.12, 0.35))
    grad = np.linspace(rng.uniform(0.6, 1.4), rng.uniform(0.6, 1.4), gh, dtype=np.float32)[:, None, None]
    pane = glass * grad * (1 + 0.25 * fractal_noise(rng, gh, gw, cell=max(2, gw / 2), octaves=3))[..., None]
    state = rng.choice(["glass", "curtain", "blind", "lit", "shutter"], p=[0.35, 0.25, 0.15, 0.1, 0.15])
    if state == "curtain":
        c = hsv(rng.random(), rng.uniform(0.1, 0.6), rng.uniform(0.5, 0.95))
        cw = int(gw * rng.uniform(0.2, 0.5))
        folds = 1 + 0.15 * np.sin(np.arange(cw) * rng.uniform(0.8, 1.6))[None, :, None]
        pane[:, :cw] = c * folds
        if rng.random() < 0.5:
            pane[:, gw - cw:] = c * folds[:, ::-1]
    elif state == "blind":
        drop = int(gh * rng.uniform(0.2, 0.9))
        slat = np.where((np.arange(drop) // max(1, texels(0.05, texel))) % 2 == 0, 1.0, 0.85)
        pane[:drop] = hsv(rng.uniform(0, 1), rng.uniform(0, 0.2), rng.uniform(0.7, 0.95)) * slat[:, None, None]
    elif state == "lit":
        pane = hsv(rng.uniform(0.1, 0.16), rng.uniform(0.3, 0.7), rng.uniform(0.75, 1.0)) * grad
    elif state == "shutter" and shutter is not None:
        stripes = np.where((np.arange(gh) // max(1, texels(0.06, texel))) % 2 == 0, 1.0, 0.75)
        pane = jitter_colour(rng, shutter, 0.15) * stripes[:, None, None] * np.ones((1, gw, 1), np.float32)
    img[gy0:gy1, gx0:gx1] = pane
    if rng.random() < 0.6 and gw > 6:  # mullion / transom
        img[gy0:gy1, gx0 + gw // 2:gx0 + gw // 2 + max(1, ft // 2)] = frame
        if rng.random() < 0.5:
            ty = gy0 + int(gh * rng.uniform(0.25, 0.4))
            img[ty:ty + max(1, ft // 2), gx0:gx1] = frame
    img[y1:min(img.shape[0], y1 + ft), max(0, x0 - ft):x1 + ft] = frame * 0.9  # sill


def side_wall(rng: Rng, width_m: float, height_m: float, texel: float) -> tuple[np.ndarray, bool]:
    """A building's side wall: mostly plain paint (texture-less), sometimes rough plaster.
    Returns the texture and whether it is texture-less."""
    w, h = texels(width_m, texel), texels(height_m, texel)
    colour = hsv(rng.uniform(0, 0.15), rng.uniform(0.05, 0.3), rng.uniform(0.55, 0.85))
    if rng.random() < 0.6:
        return flat(rng, h, w, colour), True
    img = np.empty((h, w, 3), np.float32)
    img[:] = colour
    img = modulate(img, fractal_noise(rng, h, w, cell=texels(1.5, texel)), 0.12)
    return np.clip(img, 0, 1), False


def asphalt(rng: Rng, length_m: float, width_m: float, texel: float) -> np.ndarray:
    """A road along the texture's x axis: asphalt, patches, cracks, dashed centre line and edge lines
    with irregular dashes, a crossing, manholes and stains."""
    w, h = texels(length_m, texel), texels(width_m, texel)
    tone = rng.uniform(0.22, 0.32)
    img = np.full((h, w, 3), tone, np.float32) * np.array([1.0, 1.0, 1.03], np.float32)
    img = modulate(img, fractal_noise(rng, h, w, cell=texels(4.0, texel), octaves=5), 0.12)
    img = modulate(img, rng.standard_normal((h, w)).astype(np.float32), 0.08)
    for _ in range(int(length_m * width_m / 30)):  # repair patches
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        pw, ph = texels(rng.uniform(0.5, 3.0), texel), texels(rng.uniform(0.5, 2.0), texel)
        img[y:y + ph, x:x + pw] *= rng.uniform(0.75, 1.25)
    for _ in range(int(length_m / 3)):  # cracks
        pts = np.cumsum(rng.normal(0, 6, (8, 2)), 0) + [rng.integers(0, w), rng.integers(0, h)]
        cv2.polylines(img, [pts.astype(np.int32)], False, (tone * 0.4,) * 3, 1, cv2.LINE_AA)
    paint = np.array([0.9, 0.9, 0.85], np.float32)
    lw = max(1, texels(0.12, texel))
    cy = h // 2
    x = int(rng.uniform(0, 3) / texel)
    while x < w:  # dashed centre line
        dash = texels(rng.uniform(2.6, 3.4), texel)
        img[cy - lw // 2:cy + (lw + 1) // 2, x:x + dash] = paint * rng.uniform(0.75, 1.0)
        x += dash + texels(rng.uniform(4.0, 6.0), texel)
    edge = texels(0.3, texel)
    img[edge:edge + lw] = img[edge:edge + lw] * 0.3 + paint * 0.7
    img[h - edge - lw:h - edge] = img[h - edge - lw:h - edge] * 0.3 + paint * 0.7
    cx = int(rng.uniform(0.3, 0.7) * w)  # zebra crossing with worn stripes
    for k in range(int(width_m / 1.0)):
        y0 = int(k * 1.0 / texel)
        img[y0:y0 + texels(0.5, texel), cx:cx + texels(3.0, texel)] = paint * rng.uniform(0.6, 0.95)
    for _ in range(max(1, int(length_m / 12))):
        centre = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        cv2.circle(img, centre, texels(0.35, texel), (0.15, 0.15, 0.16), -1, cv2.LINE_AA)
        cv2.circle(img, centre, texels(0.35, texel), (0.35, 0.35, 0.35), 1, cv2.LINE_AA)
    stains = np.clip(fractal_noise(rng, h, w, cell=texels(1.0, texel), octaves=3) - 1.5, 0, None)
    img = modulate(img, -stains, 0.3)
    return np.clip(img, 0, 1)


def pavement(rng: Rng, length_m: float, width_m: float, texel: float) -> np.ndarray:
    """Sidewalk: tiles whose size, tone and wear vary, dark joints, and a curb stone band."""
    w, h = texels(length_m, texel), texels(width_m, texel)
    base = hsv(rng.uniform(0.05, 0.12), rng.uniform(0.03, 0.2), rng.uniform(0.5, 0.7))
    tile = rng.uniform(0.35, 0.6)
    tp = max(2, texels(tile, texel))
    rows, cols = h // tp + 1, w // tp + 2
    jitter = rng.uniform(0.8, 1.2, (rows, cols)).astype(np.float32)
    yy = np.arange(h) // tp
    offset = (yy % 2) * int(tp * rng.uniform(0.0, 0.5))
    xx = (np.arange(w)[None, :] + offset[:, None]) // tp
    img = np.empty((h, w, 3), np.float32)
    img[:] = base
    img *= jitter[yy[:, None], xx][..., None]
    joints = ((np.arange(h) % tp) == 0)[:, None] | (((np.arange(w)[None, :] + offset[:, None]) % tp) == 0)
    img[joints] *= 0.6
    img = modulate(img, fractal_noise(rng, h, w, cell=texels(3.0, texel), octaves=5), 0.1)
    curb = texels(0.25, texel)
    img[:curb] = hsv(0, 0, rng.uniform(0.6, 0.75)) * (1 + 0.05 * rng.standard_normal((curb, w, 1)))
    return np.clip(img, 0, 1)


def clothing(rng: Rng, width_m: float, height_m: float, texel: float) -> np.ndarray:
    """A pedestrian's wrap-around texture: hair and face, shirt (plain, striped or printed),
    trousers, shoes."""
    w, h = texels(width_m, texel), texels(height_m, texel)
    img = np.empty((h, w, 3), np.float32)
    fr = lambda f: int(h * f)  # noqa: E731
    skin = hsv(rng.uniform(0.03, 0.1), rng.uniform(0.25, 0.6), rng.uniform(0.35, 0.9))
    hair = hsv(rng.uniform(0.05, 0.12), rng.uniform(0.2, 0.8), rng.uniform(0.05, 0.6))
    shirt = hsv(rng.random(), rng.uniform(0.2, 0.9), rng.uniform(0.2, 0.95))
    pants = hsv(rng.uniform(0.55, 0.7) if rng.random() < 0.5 else rng.random(), rng.uniform(0.1, 0.7),
                rng.uniform(0.1, 0.6))
    img[:fr(0.05)] = hair
    img[fr(0.05):fr(0.13)] = skin
    img[fr(0.13):fr(0.5)] = shirt
    if rng.random() < 0.4:
        period = max(2, int(rng.integers(2, 6)))
        stripes = (np.arange(fr(0.5) - fr(0.13)) // period) % 2 == 0
        img[fr(0.13):fr(0.5)][stripes] = jitter_colour(rng, 1 - shirt, 0.2)
    elif rng.random() < 0.5:
        random_blobs(img, rng, (0, fr(0.2), w, fr(0.45)), 3)
    img[fr(0.5):fr(0.95)] = pants
    img[fr(0.95):] = hsv(0, 0, rng.uniform(0.05, 0.3))
    img = modulate(img, fractal_noise(rng, h, w, cell=6, octaves=3), 0.12)
    return np.clip(img, 0, 1)


def car_side(rng: Rng, length_m: float, height_m: float, texel: float, body: np.ndarray) -> np.ndarray:
    """A car seen from the side: body colour, dark window band, wheels, door seams."""
    w, h = texels(length_m, texel), texels(height_m, texel)
    img = np.empty((h, w, 3), np.float32)
    img[:] = body
    grad = np.linspace(1.15, 0.8, h, dtype=np.float32)[:, None, None]
    img *= grad
    wy0, wy1 = int(h * 0.08), int(h * 0.42)
    wx0, wx1 = int(w * rng.uniform(0.18, 0.26)), int(w * rng.uniform(0.78, 0.88))
    glass = hsv(0.58, 0.2, rng.uniform(0.1, 0.25))
    img[wy0:wy1, wx0:wx1] = glass * (1 + 0.3 * fractal_noise(rng, wy1 - wy0, wx1 - wx0, cell=10, octaves=2))[..., None]
    img[wy0:wy1, (wx0 + wx1) // 2:(wx0 + wx1) // 2 + 2] = body * 0.6
    for fx in (rng.uniform(0.16, 0.22), rng.uniform(0.78, 0.84)):
        cv2.circle(img, (int(w * fx), h - int(h * 0.1)), int(h * 0.22), (0.05, 0.05, 0.05), -1, cv2.LINE_AA)
        cv2.circle(img, (int(w * fx), h - int(h * 0.1)), int(h * 0.11), (0.55, 0.55, 0.57), -1, cv2.LINE_AA)
    for fx in (0.45, 0.65):
        img[wy1:int(h * 0.8), int(w * fx)] *= 0.6
    img = modulate(img, fractal_noise(rng, h, w, cell=12, octaves=2), 0.04)
    return np.clip(img, 0, 1)


def car_end(rng: Rng, width_m: float, height_m: float, texel: float, body: np.ndarray, front: bool) -> np.ndarray:
    w, h = texels(width_m, texel), texels(height_m, texel)
    img = np.empty((h, w, 3), np.float32)
    img[:] = body * np.linspace(1.1, 0.8, h, dtype=np.float32)[:, None, None]
    img[int(h * 0.08):int(h * 0.42), int(w * 0.1):int(w * 0.9)] = hsv(0.58, 0.2, 0.15)
    light = (0.95, 0.95, 0.85) if front else (0.8, 0.1, 0.1)
    ly0, ly1 = int(h * 0.5), int(h * 0.62)
    img[ly0:ly1, int(w * 0.05):int(w * 0.22)] = light
    img[ly0:ly1, int(w * 0.78):int(w * 0.95)] = light
    img[int(h * 0.7):int(h * 0.82), int(w * 0.35):int(w * 0.65)] = (0.9, 0.9, 0.9)  # plate
    put_text(img, rng, int(w * 0.35), int(h * 0.7), int(w * 0.65), int(h * 0.82), np.array([0.1, 0.1, 0.1]))
    return np.clip(img, 0, 1)


def noisy_colour(rng: Rng, w: int, h: int, colour: np.ndarray, amount: float = 0.08) -> np.ndarray:
    img = np.empty((h, w, 3), np.float32)
    img[:] = colour
    return np.clip(modulate(img, fractal_noise(rng, h, w, cell=max(2, min(w, h) / 3), octaves=3), amount), 0, 1)


# --------------------------------------------------------------------------- indoor


def wood(rng: Rng, width_m: float, height_m: float, texel: float, planks: bool = False) -> np.ndarray:
    """Wood grain along x (stretched noise and ring lines); ``planks`` adds boards with their own tone."""
    w, h = texels(width_m, texel), texels(height_m, texel)
    base = hsv(rng.uniform(0.05, 0.11), rng.uniform(0.35, 0.7), rng.uniform(0.3, 0.75))
    grain = fractal_noise(rng, w, h, cell=max(2, h / 6), octaves=4, aspect=8.0).T
    rings = np.sin(grain * rng.uniform(3, 6) + fractal_noise(rng, h, w, cell=max(2, h / 3), octaves=2))
    img = np.empty((h, w, 3), np.float32)
    img[:] = base
    img = modulate(img, 0.6 * grain + 0.4 * rings, 0.12)
    if planks:
        bh = max(2, texels(rng.uniform(0.12, 0.2), texel))
        rows = h // bh + 1
        tone = rng.uniform(0.8, 1.2, rows).astype(np.float32)
        img *= tone[np.arange(h) // bh][:, None, None]
        img[(np.arange(h) % bh) == 0] *= 0.55
        for r in range(rows):  # board ends at random positions
            for _ in range(int(width_m / 1.5) + 1):
                x = int(rng.integers(0, w))
                img[r * bh:(r + 1) * bh, x:x + 1] *= 0.55
    return np.clip(img, 0, 1)


def poster(rng: Rng, width_m: float, height_m: float, texel: float) -> np.ndarray:
    """A framed picture: a colour gradient background, random shapes and strokes, a line of text."""
    w, h = texels(width_m, texel), texels(height_m, texel)
    c0, c1 = hsv(rng.random(), rng.uniform(0.2, 0.9), rng.uniform(0.3, 1.0)), \
        hsv(rng.random(), rng.uniform(0.2, 0.9), rng.uniform(0.2, 1.0))
    t = np.linspace(0, 1, h, dtype=np.float32)[:, None, None]
    img = (c0 * (1 - t) + c1 * t) * np.ones((1, w, 1), np.float32)
    border = max(1, texels(rng.uniform(0.02, 0.06), texel))
    random_blobs(img, rng, (border, border, w - border, h - border), int(rng.integers(6, 16)))
    if rng.random() < 0.7:
        ty0 = int(h * rng.uniform(0.72, 0.82))
        put_text(img, rng, border * 2, ty0, w - border * 2, min(h - border, ty0 + max(8, h // 8)),
                 hsv(rng.random(), rng.uniform(0, 1), rng.uniform(0, 1)))
    img = modulate(img, fractal_noise(rng, h, w, cell=max(2, w / 4), octaves=3), 0.06)
    frame = hsv(rng.uniform(0, 0.12), rng.uniform(0, 0.6), rng.uniform(0.05, 0.9))
    img[:border], img[-border:], img[:, :border], img[:, -border:] = frame, frame, frame, frame
    return np.clip(img, 0, 1)


def rug(rng: Rng, width_m: float, height_m: float, texel: float) -> np.ndarray:
    """A rug: border bands, a field of thresholded noise in two or three colours, a medallion."""
    w, h = texels(width_m, texel), texels(height_m, texel)
    palette = [hsv(rng.random(), rng.uniform(0.3, 0.9), rng.uniform(0.2, 0.9)) for _ in range(3)]
    field = fractal_noise(rng, h, w, cell=max(3, min(w, h) / 4), octaves=4)
    img = np.where((field > 0.3)[..., None], palette[1], palette[0]).astype(np.float32)
    img = np.where((field < -0.8)[..., None], palette[2], img).astype(np.float32)
    for k, frac in enumerate(sorted(rng.uniform(0.03, 0.12, 2))):
        b = max(1, int(min(w, h) * frac))
        col = palette[(k + 1) % 3] * 0.8
        cv2.rectangle(img, (b, b), (w - 1 - b, h - 1 - b), tuple(float(c) for c in col), max(1, b // 3))
    cv2.ellipse(img, (w // 2, h // 2), (int(w * rng.uniform(0.1, 0.25)), int(h * rng.uniform(0.1, 0.25))), 0, 0,
                360, tuple(float(c) for c in palette[2]), -1, cv2.LINE_AA)
    random_blobs(img, rng, (w // 3, h // 3, 2 * w // 3, 2 * h // 3), 4)
    img = modulate(img, rng.standard_normal((h, w)).astype(np.float32), 0.06)
    return np.clip(img, 0, 1)


def bookshelf(rng: Rng, width_m: float, height_m: float, texel: float) -> np.ndarray:
    """A shelf front: wooden boards and rows of books of random width, height, colour and spine marks."""
    img = wood(rng, width_m, height_m, texel)
    h, w = img.shape[:2]
    n_shelves = max(1, int(height_m / 0.38))
    board = max(1, texels(0.03, texel))
    for s in range(n_shelves):
        y_bottom = h - int(s * h / n_shelves) - board
        y_top = h - int((s + 1) * h / n_shelves) + board
        x = board
        while x < w - board:
            bw = max(1, texels(rng.uniform(0.02, 0.06), texel))
            if rng.random() < 0.08:
                x += bw * 3  # a gap
                continue
            bh = int((y_bottom - y_top) * rng.uniform(0.6, 0.95))
            colour = hsv(rng.random(), rng.uniform(0.2, 0.9), rng.uniform(0.15, 0.9))
            img[y_bottom - bh:y_bottom, x:min(w - board, x + bw)] = colour
            if bh > 6 and rng.random() < 0.5:
                band = y_bottom - int(bh * rng.uniform(0.3, 0.8))
                img[band:band + 1, x:min(w - board, x + bw)] = 1 - colour
            x += bw
    return np.clip(img, 0, 1)


def fabric(rng: Rng, width_m: float, height_m: float, texel: float) -> np.ndarray:
    w, h = texels(width_m, texel), texels(height_m, texel)
    colour = hsv(rng.random(), rng.uniform(0.2, 0.7), rng.uniform(0.25, 0.75))
    img = np.empty((h, w, 3), np.float32)
    img[:] = colour
    img = modulate(img, fractal_noise(rng, h, w, cell=max(2, min(w, h) / 3), octaves=5), 0.15)
    if rng.random() < 0.5:  # cushions
        n = int(rng.integers(2, 4))
        for k in range(n):
            x0 = int(w * (k + 0.1) / n)
            cv2.rectangle(img, (x0, 2), (int(w * (k + 0.9) / n), h // 2),
                          tuple(float(c) for c in hsv(rng.random(), 0.6, 0.7)), -1)
    return np.clip(img, 0, 1)
