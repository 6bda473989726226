"""Synthetic scenes: layout, determinism, labels, moving objects, lighting change, and the geometry test
(a static pixel back-projected with its depth into another frame lands on the same surface point),
which proves that the written poses, K and depth agree."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from scrbench.benchmark.cli import main
from scrbench.datasets import ace_layout
from scrbench.datasets.images import load_depth, load_labels, load_rgb
from scrbench.datasets.labels import Label
from scrbench.datasets.poses import validate_pose
from scrbench.datasets.scene import validate_intrinsics
from scrbench.datasets.synthetic import SyntheticConfig, generate_scene, is_complete
from scrbench.datasets.synthetic import generate as gen
from scrbench.datasets.synthetic.geometry import Quad, Texture, cast
from scrbench.datasets.synthetic.render import render_view
from scrbench.datasets.synthetic.trajectories import pose
from scrbench.errors import DataError, ScrbenchError

SMALL = SyntheticConfig(width=96, height=72, n_mapping=12, n_query=6)
KINDS = ("outdoor", "indoor")


@pytest.fixture(scope="module")
def scenes(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("synthetic")
    return {kind: generate_scene(kind, root / kind, seed=0, config=SMALL, progress=False) for kind in KINDS}


def frames(root: Path, split: str) -> list[str]:
    return sorted(p.stem for p in (root / split / "rgb").glob("*.png"))


def load(root: Path, split: str, stem: str) -> dict[str, np.ndarray]:
    return {
        "rgb": load_rgb(root / split / "rgb" / f"{stem}.png"),
        "depth": load_depth(root / split / "depth" / f"{stem}.png"),
        "labels": load_labels(root / split / "labels" / f"{stem}.png"),
        "pose": np.loadtxt(root / split / "poses" / f"{stem}.txt"),
        "K": np.loadtxt(root / split / "calibration" / f"{stem}.txt"),
    }


def all_frames(root: Path) -> list[dict[str, np.ndarray]]:
    return [load(root, split, s) for split in ("train", "test") for s in frames(root, split)]


# --------------------------------------------------------------------------- layout, determinism, reuse


@pytest.mark.parametrize("kind", KINDS)
def test_layout_is_complete(scenes, kind):
    root = scenes[kind]
    assert frames(root, "train") == [f"frame_{i:06d}" for i in range(12)]
    assert frames(root, "test") == [f"frame_{i:06d}" for i in range(12, 18)]
    for split, n in (("train", 12), ("test", 6)):
        for sub, ext in (("rgb", "png"), ("poses", "txt"), ("calibration", "txt"), ("depth", "png"),
                         ("labels", "png")):
            assert sorted(p.stem for p in (root / split / sub).glob(f"*.{ext}")) == frames(root, split)
            assert len(list((root / split / sub).iterdir())) == n
    meta = json.loads((root / "scene.json").read_text())
    assert meta["name"] == f"synthetic_{kind}_n12x6_96x72px" and meta["dataset"] == "synthetic" and meta["kind"] == kind
    assert meta["metric"] is True and meta["gt_source"] == "synthetic" and meta["seed"] == 0
    assert meta["config"] == SMALL.to_json() and meta["generator_version"]
    stem = frames(root, "train")[0]
    raw = cv2.imread(str(root / "train" / "depth" / f"{stem}.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.shape == (72, 96)
    raw = cv2.imread(str(root / "train" / "labels" / f"{stem}.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint8 and raw.shape == (72, 96)
    raw = cv2.imread(str(root / "train" / "rgb" / f"{stem}.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint8 and raw.shape == (72, 96, 3)
    text = (root / "train" / "poses" / f"{stem}.txt").read_text().split()
    assert len(text) == 16 and "incomplete" not in meta
    # the one ACE-layout writer stores shortest round-trip floats: the pose reads back exactly
    _, mapping, _ = gen.build(kind, 0, SMALL)
    assert np.array_equal(np.array([float(v) for v in text]).reshape(4, 4), mapping[0].cam_to_world)


def test_same_seed_same_bytes_and_other_seed_differs(scenes, tmp_path):
    again = generate_scene("outdoor", tmp_path / "again", seed=0, config=SMALL, progress=False)
    other = generate_scene("outdoor", tmp_path / "other", seed=1, config=SMALL, progress=False)
    files = sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(scenes["outdoor"]) for p in scenes["outdoor"].rglob("*") if p.is_file())
    for rel in files:
        assert (again / rel).read_bytes() == (scenes["outdoor"] / rel).read_bytes(), rel
    rgb = [rel for rel in files if rel.parent.name == "rgb"]
    assert len(rgb) == 18 and all((again / rel).read_bytes() != (other / rel).read_bytes() for rel in rgb)


def test_reuses_a_complete_scene_and_replaces_a_stale_one(tmp_path):
    cfg = SyntheticConfig(width=32, height=24, n_mapping=2, n_query=1)
    out = generate_scene("indoor", tmp_path / "s", seed=0, config=cfg, progress=False)
    marker = out / "train" / "rgb" / "frame_000000.png"
    before = marker.stat().st_mtime_ns
    assert generate_scene("indoor", out, seed=0, config=cfg, progress=False) == out
    assert marker.stat().st_mtime_ns == before  # untouched
    generate_scene("indoor", out, seed=0, config=cfg.replace(n_query=2), progress=False)
    assert len(list((out / "test" / "rgb").iterdir())) == 2
    meta = json.loads((out / "scene.json").read_text())
    (out / "scene.json").write_text(json.dumps({**meta, "incomplete": True}))  # an interrupted writer's mark
    assert not is_complete(out, "indoor", 0, cfg.replace(n_query=2))
    marker.unlink()  # an incomplete scene is regenerated, not reused
    generate_scene("indoor", out, seed=0, config=cfg.replace(n_query=2), progress=False)
    assert marker.is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s"]  # no temporary folders left


def test_refuses_to_overwrite_a_foreign_folder(tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    with pytest.raises(DataError, match="refusing to overwrite"):
        generate_scene("outdoor", tmp_path / "mine", config=SyntheticConfig(width=32, height=24, n_mapping=2,
                                                                            n_query=1), progress=False)
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep me"


def test_interrupted_generation_leaves_nothing(tmp_path, monkeypatch):
    calls = {"n": 0}
    real = gen.render_view

    def failing(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(gen, "render_view", failing)
    with pytest.raises(KeyboardInterrupt):
        generate_scene("outdoor", tmp_path / "s", config=SyntheticConfig(width=32, height=24, n_mapping=4,
                                                                         n_query=2), progress=False)
    assert list(tmp_path.iterdir()) == []


def test_bad_config_and_kind_are_one_line_errors():
    with pytest.raises(ScrbenchError, match="at least 16x16"):
        SyntheticConfig(width=8)
    with pytest.raises(ScrbenchError, match="at least one mapping"):
        SyntheticConfig(n_query=0)
    with pytest.raises(ScrbenchError, match="unknown synthetic scene kind 'forest'"):
        generate_scene("forest", Path("unused"))


# --------------------------------------------------------------------------- labels, moving objects, light


def test_each_expected_label_is_present(scenes):
    outdoor = np.stack([f["labels"] for f in all_frames(scenes["outdoor"])])
    indoor = np.stack([f["labels"] for f in all_frames(scenes["indoor"])])
    for label in (Label.TEXTURED, Label.DYNAMIC, Label.SKY):
        assert (outdoor == label).mean() > 0.005, label
    for label in (Label.TEXTURED, Label.TEXTURELESS, Label.DYNAMIC):
        assert (indoor == label).mean() > 0.005, label
    assert not (indoor == Label.SKY).any()  # a closed room
    assert set(np.unique(outdoor)) <= {int(v) for v in Label}


@pytest.mark.parametrize("kind", KINDS)
def test_depth_is_zero_exactly_on_sky_and_positive_elsewhere(scenes, kind):
    for f in all_frames(scenes[kind]):
        sky = f["labels"] == Label.SKY
        assert np.all(f["depth"][sky] == 0)
        assert np.all(f["depth"][~sky] > 0.1)
        dyn = f["labels"] == Label.DYNAMIC
        assert np.all(f["depth"][dyn] > 0.5)  # the camera never stands inside a moving object


def test_texture_less_surfaces_are_flat_and_textured_ones_are_not(scenes):
    """Texture-less means one colour with only tiny noise: inside such a region (away from its
    edges) the clean rendering varies only through the smooth shading."""
    model, mapping, _ = gen.build("indoor", 0, SMALL)
    K = gen.intrinsics(SMALL)
    view = render_view(model, K, mapping[3].cam_to_world, 96, 72, mapping[3].time, "mapping")
    gray = cv2.cvtColor(view.rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    lap = np.abs(cv2.Laplacian(gray, cv2.CV_32F))
    # medians: the edges between two walls (both texture-less) are not texture
    for label, test in ((Label.TEXTURELESS, lambda v: v < 1.5), (Label.TEXTURED, lambda v: v > 4.0)):
        inner = cv2.erode((view.labels == label).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        assert inner.sum() > 50
        assert test(float(np.median(lap[inner]))), (label, np.median(lap[inner]))


@pytest.mark.parametrize("kind", KINDS)
def test_moving_objects_are_placed_differently_in_every_frame(kind):
    model, mapping, queries = gen.build(kind, 0, SMALL)
    K = gen.intrinsics(SMALL)
    views = [render_view(model, K, s.cam_to_world, 96, 72, s.time, "mapping") for s in mapping]
    shot = next(s for s, v in zip(mapping, views, strict=True) if (v.labels == Label.DYNAMIC).sum() > 50)
    masks, depths = [], []
    for dt in (0.0, 1.0, 2.0, 700.0):
        view = render_view(model, K, shot.cam_to_world, 96, 72, shot.time + dt, "mapping")
        masks.append(view.labels == Label.DYNAMIC)
        depths.append(view.depth)
    for m, d in zip(masks[1:], depths[1:], strict=True):
        assert (m != masks[0]).sum() > 20  # same pose, another time: the movers are elsewhere
        static = ~m & ~masks[0]
        assert np.array_equal(depths[0][static], d[static])  # the rest is unchanged
    times = [s.time for s in mapping + queries]
    assert len(set(times)) == len(times)  # every frame has its own time, hence its own placement


def test_indoor_query_lighting_differs_and_outdoor_does_not():
    for kind, expect_change in (("indoor", True), ("outdoor", False)):
        model, mapping, _ = gen.build(kind, 0, SMALL)
        K = gen.intrinsics(SMALL)
        shot = mapping[4]
        a = render_view(model, K, shot.cam_to_world, 96, 72, shot.time, "mapping")
        b = render_view(model, K, shot.cam_to_world, 96, 72, shot.time, "query")
        static = (a.labels != Label.DYNAMIC) & (a.labels != Label.SKY)
        ratio = b.rgb[static].astype(float).mean(0) / a.rgb[static].astype(float).mean(0)
        if expect_change:
            assert ratio.mean() < 0.9 and ratio[0] / ratio[2] > 1.1, ratio  # darker and warmer
        else:
            assert np.allclose(ratio, 1.0, atol=1e-9)


@pytest.mark.parametrize("kind, expect_change", [("indoor", True), ("outdoor", False)])
def test_same_surface_looks_different_in_the_query_split_indoors(scenes, kind, expect_change):
    """On the written files: intensities of query pixels against those of the same surface points
    seen in the nearest mapping frame (matched through depth and poses)."""
    root = scenes[kind]
    mapping = [load(root, "train", s) for s in frames(root, "train")]
    ratios = []
    for s in frames(root, "test"):
        q = load(root, "test", s)
        m = min(mapping, key=lambda f: np.linalg.norm(f["pose"][:3, 3] - q["pose"][:3, 3]))
        src, dst, ok = correspondences(q, m)
        if ok.sum() < 100:
            continue
        iq = q["rgb"].astype(float).mean(2)[src[0][ok], src[1][ok]]
        im = m["rgb"].astype(float).mean(2)[dst[0][ok], dst[1][ok]]
        ratios.append(iq.mean() / im.mean())
    assert len(ratios) >= 3
    median = float(np.median(ratios))
    if expect_change:
        assert median < 0.88, ratios
    else:
        assert abs(median - 1.0) < 0.05, ratios


# --------------------------------------------------------------------------- geometry


def correspondences(a: dict, b: dict, tol: float = 0.003):
    """Back-project A's static pixels with their depth, move them into B, and look B's depth up there
    (bilinear in inverse depth, which is exact on planes; points that land on a moving object in B are
    left out, as it may stand in front of them). Returns A's (rows, cols), B's nearest
    (rows, cols) and a mask of points where B's depth equals the transformed point's z within ``tol``
    (relative), and stores diagnostics in ``correspondences.last``."""
    h, w = a["depth"].shape
    rows, cols = np.nonzero((a["depth"] > 0) & (a["labels"] != Label.DYNAMIC))
    z = a["depth"][rows, cols].astype(np.float64)
    pix = np.stack([cols + 0.5, rows + 0.5, np.ones_like(z)])
    X_cam = np.linalg.inv(a["K"]) @ pix * z
    X_world = a["pose"][:3, :3] @ X_cam + a["pose"][:3, 3:4]
    Tb = np.linalg.inv(b["pose"])
    Y = Tb[:3, :3] @ X_world + Tb[:3, 3:4]
    uvw = b["K"] @ Y
    u, v = uvw[0] / uvw[2], uvw[1] / uvw[2]
    inside = (Y[2] > 0.1) & (u >= 1) & (u < w - 1) & (v >= 1) & (v < h - 1)
    rows, cols, Y, u, v = rows[inside], cols[inside], Y[:, inside], u[inside], v[inside]
    static_b = b["labels"][np.floor(v).astype(int), np.floor(u).astype(int)] != Label.DYNAMIC
    rows, cols, Y, u, v = rows[static_b], cols[static_b], Y[:, static_b], u[static_b], v[static_b]
    inv = np.where(b["depth"] > 0, 1.0 / np.maximum(b["depth"], 1e-6), 0.0)
    x, y = u - 0.5, v - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    inv_b = ((1 - fx) * (1 - fy) * inv[y0, x0] + fx * (1 - fy) * inv[y0, x0 + 1]
             + (1 - fx) * fy * inv[y0 + 1, x0] + fx * fy * inv[y0 + 1, x0 + 1])
    with np.errstate(divide="ignore"):
        depth_b = 1.0 / inv_b
    rb, cb = np.floor(v).astype(int), np.floor(u).astype(int)
    agree = np.abs(depth_b - Y[2]) < tol * Y[2] + 0.002
    four = np.stack([b["depth"][y0, x0], b["depth"][y0, x0 + 1], b["depth"][y0 + 1, x0], b["depth"][y0 + 1, x0 + 1]])
    nearest = np.where(four > 0, four, np.inf).min(0)  # the nearest surface around the point in B
    correspondences.last = {"n_source": int(inside.size), "depth_b": depth_b, "nearest_b": nearest, "z": Y[2],
                            "labels_a": a["labels"][rows, cols], "labels_b": b["labels"][rb, cb]}
    return (rows, cols), (rb, cb), agree


def _pairs(root: Path) -> list[tuple[dict, dict, bool]]:
    """(A, B, same lighting): neighbouring mapping frames, and each query with its nearest mapping frame."""
    mapping = [load(root, "train", s) for s in frames(root, "train")]
    queries = [load(root, "test", s) for s in frames(root, "test")]
    pairs = [(mapping[i], mapping[i + 1], True) for i in range(0, len(mapping) - 1, 2)]
    for q in queries:
        near = min(mapping, key=lambda f: np.linalg.norm(f["pose"][:3, 3] - q["pose"][:3, 3]))
        pairs.append((q, near, False))
    return pairs


def _photometric_error(a: dict, b: dict, src, dst, ok) -> float:
    ia, ib = a["rgb"].astype(float).mean(2), b["rgb"].astype(float).mean(2)
    return float(np.abs(ia[src[0][ok], src[1][ok]] - ib[dst[0][ok], dst[1][ok]]).mean())


@pytest.mark.parametrize("kind", KINDS)
def test_back_projected_pixels_land_on_the_same_surface_in_another_frame(scenes, kind):
    n_checked, agreeing = 0, []
    for a, b, same_light in _pairs(scenes[kind]):
        src, dst, agree = correspondences(a, b)
        last = correspondences.last
        if agree.size < 200:
            continue  # little overlap between these two views
        n_checked += agree.size
        # most points are seen at exactly their depth (0.3 %); the rest are occluded (B sees something nearer)
        assert agree.mean() > 0.6, agree.mean()  # the rest: occluded (street lamps, furniture)
        agreeing.append(agree.mean())
        see_through = last["nearest_b"] > last["z"] * 1.003 + 0.002
        assert see_through.mean() < 0.01, see_through.mean()  # B never sees past a surface point of A
        labels_agree = last["labels_a"][agree] == last["labels_b"][agree]
        assert labels_agree.mean() > 0.97, labels_agree.mean()
        if same_light:  # Lambertian shading: the same point has the same intensity, up to sensor noise
            assert _photometric_error(a, b, src, dst, agree) < 8.0
    assert n_checked > 10_000 and np.mean(agreeing) > 0.85


@pytest.mark.parametrize("kind", KINDS)
def test_geometry_check_fails_for_a_wrong_pose(scenes, kind):
    """The same check with the second camera moved by 10 cm, or with K's principal point off by a
    pixel and a half, falls apart: it really measures agreement of poses, K and depth."""
    counts = {"good": [], "z": [], "x": [], "K": []}
    for a, b, _ in _pairs(scenes[kind]):
        variants = {"good": b, "z": dict(b, pose=b["pose"].copy()), "x": dict(b, pose=b["pose"].copy()),
                    "K": dict(b, K=b["K"].copy())}
        variants["z"]["pose"][:3, 3] += b["pose"][:3, 2] * 0.1
        variants["x"]["pose"][:3, 3] += b["pose"][:3, 0] * 0.1
        variants["K"]["K"][0, 2] += 1.5
        for name, bb in variants.items():
            _, _, agree = correspondences(a, bb)
            counts[name].append(agree.mean() if agree.size >= 200 else np.nan)
    good = np.nanmean(counts["good"])
    assert good > 0.8
    assert np.nanmean(counts["z"]) < 0.3 * good
    assert np.nanmean(counts["x"]) < 0.8 * good  # a sideways shift barely changes depth on facing walls
    assert np.nanmean(counts["K"]) < 0.6 * good


def row_world_z(fr: dict, r: int) -> np.ndarray:
    """World heights of the static points that image row ``r`` sees."""
    w = fr["depth"].shape[1]
    ok = (fr["depth"][r] > 0) & (fr["labels"][r] != Label.DYNAMIC)
    pix = np.stack([np.arange(w) + 0.5, np.full(w, r + 0.5), np.ones(w)])[:, ok]
    X = fr["pose"][:3, :3] @ (np.linalg.inv(fr["K"]) @ pix * fr["depth"][r][ok]) + fr["pose"][:3, 3:4]
    return X[2]


@pytest.mark.parametrize("kind", KINDS)
def test_calibration_and_pose_conventions(scenes, kind):
    """K is a centred pinhole; cameras are upright with y pointing down in the world; the image's top
    shows higher world points than its bottom (so rows grow downwards with camera y); outdoors the
    bottom rows see the ground (z = 0 road or 0.15 m sidewalk)."""
    f = SMALL.focal_px
    ground_z = []
    for fr in all_frames(scenes[kind]):
        np.testing.assert_allclose(fr["K"], [[f, 0, 48], [0, f, 36], [0, 0, 1]])
        validate_intrinsics(fr["K"], "K")
        T = validate_pose(fr["pose"], "pose")
        R = T[:3, :3]
        assert R[:, 1] @ [0, 0, 1] < -0.8          # camera y points down
        assert abs(R[:, 0] @ [0, 0, 1]) < 0.1      # x stays horizontal (small roll)
        assert abs(R[:, 2] @ [0, 0, 1]) < 0.5      # looks roughly horizontally along +z
        h = fr["depth"].shape[0]
        top, bottom = row_world_z(fr, 0), row_world_z(fr, h - 1)
        if top.size and bottom.size:
            assert np.median(top) > np.median(bottom) + 0.5
        if bottom.size:
            ground_z.append(np.median(bottom))
        if kind == "outdoor":
            sky_rows = np.nonzero(fr["labels"] == Label.SKY)[0]
            if sky_rows.size:
                assert sky_rows.mean() < h / 2   # the sky is in the upper part of the image
    if kind == "outdoor":
        ground_z = np.array(ground_z)
        assert np.mean((ground_z > -0.01) & (ground_z < 0.16)) > 0.9, ground_z
    else:
        assert np.mean(np.array(ground_z) < 0.5) > 0.9  # floor, rugs, low furniture


def test_ray_caster_depth_is_z_depth_along_the_optical_axis():
    """A wall 5 m ahead: every pixel's depth is 5 (z-depth, not the Euclidean ray length), and the
    hit coordinates follow the ray."""
    tex = Texture(np.zeros((4, 4, 3), np.float32))
    wall = Quad(origin=np.array([5.0, 10.0, 10.0]), u=np.array([0, -1.0, 0]), v=np.array([0, 0, -1.0]),
                size_u=20.0, size_v=20.0, texture=tex, label=Label.TEXTURED)
    T = pose(np.zeros(3), yaw=0.0, pitch=0.0)  # looking along +x
    K = np.array([[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]])
    hits = cast([wall], K, T, 64, 48)
    np.testing.assert_allclose(hits.depth, 5.0)
    j, i = 63, 47  # the bottom right pixel: right = -y in the world, down = -z
    x_right = (j + 0.5 - 32) / 50 * 5
    y_down = (i + 0.5 - 24) / 50 * 5
    np.testing.assert_allclose(hits.a[i, j], 10.0 + x_right)
    np.testing.assert_allclose(hits.b[i, j], 10.0 + y_down)
    back = pose(np.zeros(3), yaw=math.pi, pitch=0.0)  # looking away: nothing
    assert np.all(hits.index >= 0) and np.all(cast([wall], K, back, 64, 48).index == -1)
    behind = pose(np.array([6.0, 0, 0]), yaw=math.pi, pitch=0.0)  # the back face is culled
    assert np.all(cast([wall], K, behind, 64, 48).index == -1)


def _path_distance(point: np.ndarray, centres: np.ndarray) -> float:
    """Distance from a point to the polyline through ``centres``, by dense sampling of its segments
    (independent of the generator's own projection)."""
    t = np.linspace(0.0, 1.0, 201)[:, None]
    dense = np.concatenate([a + t * (b - a) for a, b in itertools.pairwise(centres)])
    return float(np.linalg.norm(dense - point, axis=1).min())


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_queries_walk_off_the_mapping_path(kind, seed):
    """The default scenes' queries are a later walk of their own: every query centre lies 0.5-1.5 m
    from the mapping path (each walk's polyline, checked by dense sampling, so also between two
    mapping frames), at least 0.5 m from every mapping camera, at other heights and headings than
    the mapping camera each is nearest."""
    cfg = SyntheticConfig()
    _, mapping, queries = gen.build(kind, seed, cfg)
    centres = np.stack([s.cam_to_world[:3, 3] for s in mapping])
    half = len(mapping) - len(mapping) // 2
    walks = [centres[:half], centres[half:]]
    q = np.stack([s.cam_to_world[:3, 3] for s in queries])
    off = np.array([min(_path_distance(c, w) for w in walks) for c in q])
    assert off.min() >= 0.5 - 1e-3 and off.max() <= 1.5 + 1e-3, off
    nearest = np.linalg.norm(q[:, None] - centres[None], axis=2).min(1)
    assert nearest.min() >= 0.5 and np.median(nearest) > 0.7, nearest
    near = np.linalg.norm(q[:, None] - centres[None], axis=2).argmin(1)
    heights = np.abs(q[:, 2] - centres[near, 2])
    assert np.median(heights) > 0.12, heights  # not at the height of the mapping camera they are nearest
    # headings differ from the nearest mapping camera's by more than a between-frames jitter
    R = np.stack([s.cam_to_world[:3, :3] for s in mapping])
    angles = []
    for shot in queries:
        i = int(np.argmin(np.linalg.norm(centres - shot.cam_to_world[:3, 3], axis=1)))
        cos = (np.trace(R[i].T @ shot.cam_to_world[:3, :3]) - 1) / 2
        angles.append(math.degrees(math.acos(np.clip(cos, -1, 1))))
    assert np.median(angles) > 5.0, angles


@pytest.mark.parametrize("kind", KINDS)
def test_written_queries_keep_their_distance_from_the_mapping_frames(scenes, kind):
    """On the written files of a small scene: no query pose sits on or right beside a mapping pose."""
    root = scenes[kind]
    mapping = np.stack([load(root, "train", s)["pose"] for s in frames(root, "train")])
    for s in frames(root, "test"):
        q = load(root, "test", s)["pose"]
        assert np.linalg.norm(mapping[:, :3, 3] - q[:3, 3], axis=1).min() >= 0.5


def test_query_walk_that_cannot_be_placed_is_a_one_line_error():
    with pytest.raises(ScrbenchError, match="query_off_path_m"):
        SyntheticConfig(query_off_path_m=(1.0, 0.5))
    with pytest.raises(ScrbenchError, match=r"no place for query 0 within 40\.0-41\.0 m"):
        gen.build("indoor", 0, SyntheticConfig(n_mapping=4, n_query=2, query_off_path_m=(40.0, 41.0)))


# --------------------------------------------------------------------------- command line and reader


def test_scrbench_synth_writes_a_scene_the_ace_reader_reads(tmp_path, capsys):
    out = tmp_path / "street"
    args = ["synth", "outdoor", str(out), "--seed", "3", "--frames", "4", "2", "--width", "64", "--height", "48"]
    assert main(args) == 0
    assert "4 mapping + 2 query" in capsys.readouterr().err
    assert json.loads((out / "scene.json").read_text())["seed"] == 3
    assert main(args) == 0
    assert "reused" in capsys.readouterr().err
    assert main(["synth", "outdoor", str(tmp_path / "x"), "--width", "8"]) == 2
    assert capsys.readouterr().err.strip().count("\n") == 0  # one line
    scene = ace_layout.read_ace_scene(out)
    assert len(scene.mapping) == 4 and len(scene.queries) == 2
    assert scene.name == "synthetic_outdoor_seed3_n4x2_64x48px" and scene.dataset == "synthetic"  # the changes named
    assert scene.metadata["metric"] is True and scene.metadata["gt_source"] == "synthetic"
    assert all(f.depth is not None and f.labels is not None for f in scene.frames)
    np.testing.assert_allclose(scene.mapping[1].cam_to_world, np.loadtxt(out / "train/poses/frame_000001.txt"))
