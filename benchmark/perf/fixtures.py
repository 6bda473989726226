"""Synthetic inputs with exact geometry, made in milliseconds: the benchmark steps measure on them and
the tests build on them (``tests/helpers`` re-exports ``planar_scene``), so one copy serves both.

- ``planar_scene``: posed cameras in front of a textured wall, images rendered by homography;
- ``synthetic_estimates``: estimated / ground-truth pose stacks for the scorer;
- ``synthetic_buffer``: a training buffer of random features over real camera geometry;
- ``grid_query`` / ``grid_correspondences``: one query's 2D-3D correspondences as ACE's head
  produces them, with the true pose (the DSAC* tests use the same ones).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import torch

    from scrbench.datasets.scene import Scene
    from scrbench.methods.common.buffer import TrainingBuffer


def look_at(center: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera-to-world pose (OpenCV axes) at ``center`` looking at ``target``, y pointing down."""
    z = target - center
    z = z / np.linalg.norm(z)
    x = np.cross(np.array([0.0, -1.0, 0.0]), z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = center
    return T


def planar_scene(root: Path, n_mapping: int = 6, n_queries: int = 2, size: tuple[int, int] = (64, 96),
                 seed: int = 0, ring: bool = False) -> Scene:
    """Cameras in a box in front of a textured wall at z = 5 m, each image (``size`` = height, width)
    rendered by the wall's homography and written as PNG under ``root``. The geometry is exact, so
    the same scene serves mapping, buffer fill and mask measurements.

    ``ring`` puts the mapping cameras evenly on a circle of radius 0.5 m (queries inside it): every
    split of a circle through its centre is an equally good 2-means clustering, so which one an
    ensemble picks depends on its seed alone."""
    import cv2
    from scipy.spatial.transform import Rotation

    from scrbench.datasets.scene import Frame, Scene

    rng = np.random.default_rng(seed)
    h, w = size
    f = 0.9 * w
    K = np.array([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1.0]])
    tex = cv2.resize(rng.integers(0, 255, (60, 90), dtype=np.uint8), (900, 600), interpolation=cv2.INTER_CUBIC)
    root.mkdir(parents=True, exist_ok=True)

    def render(T: np.ndarray) -> np.ndarray:
        # wall points (X, Y, 5) <-> texture pixel (100*(X+4.5), 100*(Y+3))
        w2c = np.linalg.inv(T)
        P = K @ w2c[:3]
        H_wall_to_img = P[:, [0, 1, 3]] + np.outer(P[:, 2], [0, 0, 5.0])
        tex_to_wall = np.array([[0.01, 0, -4.5], [0, 0.01, -3.0], [0, 0, 1]])
        return cv2.warpPerspective(tex, H_wall_to_img @ tex_to_wall, (w, h))

    frames = []
    for i in range(n_mapping + n_queries):
        c = np.array([rng.uniform(-1, 1), rng.uniform(-0.3, 0.3), rng.uniform(-0.5, 0.5)])
        if ring and i < n_mapping:
            angle = 2 * np.pi * i / n_mapping
            c = np.array([0.5 * np.cos(angle), 0.0, 0.5 * np.sin(angle)])
        elif ring:
            c *= 0.3
        T = look_at(c, np.array([c[0] * 0.5, 0.0, 5.0]))
        T[:3, :3] = T[:3, :3] @ Rotation.from_euler("z", rng.uniform(-5, 5), degrees=True).as_matrix()
        path = root / f"{i:03d}.png"
        cv2.imwrite(str(path), render(T))
        frames.append(Frame(id=f"{i:03d}", image=path, K=K.copy(), cam_to_world=T))
    return Scene(name="wall", dataset="generated", mapping=tuple(frames[:n_mapping]),
                 queries=tuple(frames[n_mapping:]), metadata={"metric": True, "gt_source": "synthetic"})


def synthetic_estimates(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(estimated, ground-truth) camera-to-world stacks of ``n`` queries: random poses, estimates
    ~5 cm / ~1 deg off, every 20th a failure (NaN)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    gt = np.tile(np.eye(4), (n, 1, 1))
    gt[:, :3, :3] = Rotation.random(n, random_state=1).as_matrix()
    gt[:, :3, 3] = rng.normal(size=(n, 3)) * 10
    est = gt.copy()
    est[:, :3, 3] += rng.normal(scale=0.05, size=(n, 3))
    est[:, :3, :3] = Rotation.from_rotvec(rng.normal(scale=0.01, size=(n, 3))).as_matrix() @ gt[:, :3, :3]
    est[::20] = np.nan
    return est, gt


def synthetic_buffer(n: int, dim: int, device: torch.device | str = "cpu", views: int = 50,
                     seed: int = 0) -> TrainingBuffer:
    """Random fp16 features with real geometry: each pixel lies in front of its view's camera."""
    import torch

    from scrbench.methods.common.buffer import TrainingBuffer

    g = torch.Generator().manual_seed(seed)
    K = torch.tensor([[400.0, 0, 160], [0, 400.0, 120], [0, 0, 1]]).repeat(views, 1, 1)
    w2c = torch.eye(4).repeat(views, 1, 1)
    w2c[:, :3, 3] = torch.randn(views, 3, generator=g)
    buf = TrainingBuffer(features=torch.randn(n, dim, generator=g).half(),
                         pixels=torch.rand(n, 2, generator=g) * torch.tensor([320.0, 240.0]),
                         view=torch.randint(0, views, (n,), generator=g), world_to_cam=w2c, K=K,
                         K_inv=torch.linalg.inv(K), source_frame=torch.arange(views))
    return type(buf)(**{k: v.to(device) for k, v in buf.__dict__.items()})


@dataclass
class GridQuery:
    """One query: cell-centre pixels (n, 2), world points (n, 3), K, the true camera-to-world pose
    and which cells are inliers."""

    pixels: np.ndarray
    world: np.ndarray
    K: np.ndarray
    cam_to_world: np.ndarray
    inlier: np.ndarray


def grid_query(rng: np.random.Generator, inlier_frac: float, cols: int = 80, rows: int = 60,
               noise_m: float = 0.005, outlier_m: float = 5.0) -> GridQuery:
    """The cells of a (8 cols) x (8 rows) px image at their centres (80 x 60 = 4800 for 640 x 480),
    f = 500 px; scene points 2-20 m deep, ``noise_m`` of noise on inliers, ``outlier_m`` (std) of
    error on outliers; a random rotation and a camera centre a few metres from the origin."""
    from scipy.spatial.transform import Rotation

    w, h = 8 * cols, 8 * rows
    K = np.array([[500.0, 0, w / 2], [0, 500.0, h / 2], [0, 0, 1]])
    ys, xs = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    pixels = np.stack([8 * xs + 4, 8 * ys + 4], -1).reshape(-1, 2).astype(float)
    depth = rng.uniform(2, 20, len(pixels))
    cam = np.c_[(pixels - K[:2, 2]) / K[0, 0] * depth[:, None], depth]
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
    T[:3, 3] = rng.normal(size=3) * 5
    world = cam @ T[:3, :3].T + T[:3, 3]
    inlier = rng.random(len(pixels)) < inlier_frac
    world[~inlier] += rng.normal(size=(int((~inlier).sum()), 3)) * outlier_m
    world[inlier] += rng.normal(size=(int(inlier.sum()), 3)) * noise_m
    return GridQuery(pixels, world, K, T, inlier)


def grid_correspondences(rng: np.random.Generator, inlier_frac: float, cols: int = 80, rows: int = 60,
                         noise_m: float = 0.005) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``grid_query`` as the pose-solver benchmark takes it: (pixels, world, K, c2w)."""
    q = grid_query(rng, inlier_frac, cols, rows, noise_m)
    return q.pixels, q.world, q.K, q.cam_to_world


#: Query counts of 7-Scenes' scenes (17,000 in all), the shape of the release's published estimates.
SEVEN_SCENES_QUERIES = {"chess": 2000, "fire": 2000, "heads": 1000, "office": 4000, "pumpkin": 2000,
                        "redkitchen": 5000, "stairs": 1000}
#: The methods of the release's estimates files.
PUBLISHED_METHODS = ("as", "hloc", "r2d2_rgb", "r2d2_rgbd", "dsac_rgb", "dsac_rgbd")


def published_estimates(root: Path, queries: dict[str, int] | None = None,
                        methods: tuple[str, ...] = PUBLISHED_METHODS, seed: int = 0) -> tuple[list[Path], Path]:
    """7-Scenes-shaped scenes in the ACE layout (``queries``: scene -> query count; 2 mapping frames each,
    8x8 images, source names ``seq-NN/frame-NNNNNN.color.png`` recorded) and one estimates file per scene
    and method, in the release's format and names (``<scene>_<method>.txt``, world-to-camera lines with
    two extra columns, every tenth query a centimetre or more off). Written directly (one shared PNG,
    text files), so 17,000 queries take seconds. Returns the scene folders and the estimates folder."""
    import cv2
    from scipy.spatial.transform import Rotation

    from scrbench.datasets.ace_layout import format_matrix, write_scene_metadata
    from scrbench.datasets.frame_names import SOURCE_NAMES_FILE, format_source_names

    rng = np.random.default_rng(seed)
    png = cv2.imencode(".png", np.full((8, 8, 3), 128, np.uint8))[1].tobytes()
    K = format_matrix(np.array([[525.0, 0.0, 4.0], [0.0, 525.0, 4.0], [0.0, 0.0, 1.0]]))
    estimates = root / "estimates"
    estimates.mkdir(parents=True, exist_ok=True)
    scenes = []
    for scene, n in (queries or SEVEN_SCENES_QUERIES).items():
        folder = root / scene
        c2w = np.tile(np.eye(4), (n + 2, 1, 1))
        c2w[:, :3, :3] = Rotation.random(n + 2, random_state=rng).as_matrix()
        c2w[:, :3, 3] = rng.normal(size=(n + 2, 3))
        for split, rows in (("train", range(2)), ("test", range(2, n + 2))):
            names = {}
            for folder_name in ("rgb", "poses", "calibration"):
                (folder / split / folder_name).mkdir(parents=True, exist_ok=True)
            for i in rows:
                seq, frame = (1, i) if split == "train" else (2 + (i - 2) // 1000, (i - 2) % 1000)
                stem = f"seq-{seq:02d}-frame-{frame:06d}"
                names[stem] = f"seq-{seq:02d}/frame-{frame:06d}.color.png"
                (folder / split / "rgb" / f"{stem}.png").write_bytes(png)
                (folder / split / "calibration" / f"{stem}.txt").write_text(K)
                (folder / split / "poses" / f"{stem}.txt").write_text(format_matrix(c2w[i]))
            (folder / split / SOURCE_NAMES_FILE).write_text(format_source_names(names))
            if split == "test":
                query_names = list(names.values())
        write_scene_metadata(folder, {"name": scene, "dataset": "7scenes", "metric": True, "gt_source": "D-SLAM",
                                      "prepared_by": "benchmark.perf.fixtures.published_estimates"})
        scenes.append(folder)
        w2c = np.linalg.inv(c2w[2:])
        for method in methods:
            noise = np.where(rng.random(n) < 0.1, 0.05, 0.005)[:, None] * rng.normal(size=(n, 3))
            t = w2c[:, :3, 3] + noise
            x, y, z, w = Rotation.from_matrix(w2c[:, :3, :3]).as_quat().T
            lines = [f"{name} {a:.6f} {b:.6f} {c:.6f} {d:.6f} {e:.6f} {f:.6f} {g:.6f} 0.5 0.02\n"
                     for name, a, b, c, d, e, f, g in zip(query_names, w, x, y, z, *t.T, strict=True)]
            (estimates / f"{scene}_{method}.txt").write_text("".join(lines))
    return scenes, estimates


#: Methods of a synthetic store: the rows of the paper's two main tables, so ``tables`` fills them.
STORE_METHODS = ("ace", "ace-quad", "egfs", "egfs-dual")
#: Scenes of a synthetic store: (dataset, scene) as the paper's readers name them.
STORE_SCENES = (("cambridge", "King's College"), ("cambridge", "Great Court"), ("cambridge", "Old Hospital"),
                ("cambridge", "Shop Facade"), ("cambridge", "St Mary's Church"), ("indoor6", "scene1"),
                ("indoor6", "scene2a"), ("indoor6", "scene3"), ("indoor6", "scene4a"), ("indoor6", "scene5"))


@dataclass(frozen=True)
class SyntheticStore:
    """What ``synthetic_store`` wrote: the store, the scene folders (with query images, when asked)
    and the shape of its contents."""

    path: Path
    scene_root: Path | None
    n_runs: int
    n_queries: int
    scenes: tuple[str, ...]
    methods: tuple[str, ...]
    seeds: int


def _scene_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """Ground-truth camera-to-world poses along a smooth walk (what a query sequence looks like)."""
    from scipy.spatial.transform import Rotation

    gt = np.tile(np.eye(4), (n, 1, 1))
    gt[:, :3, :3] = (Rotation.from_rotvec(np.cumsum(rng.normal(scale=0.02, size=(n, 3)), axis=0))).as_matrix()
    gt[:, :3, 3] = np.cumsum(rng.normal(scale=0.1, size=(n, 3)), axis=0)
    return gt


def _write_query_images(folder: Path, frame_ids: list[str], rng: np.random.Generator,
                        size: tuple[int, int] = (48, 64)) -> None:
    """Tiny PNGs under ``<scene>/test/rgb/`` (where the report looks for a query's picture)."""
    import cv2

    from scrbench.files import atomic_write_bytes

    base = rng.integers(0, 255, (*size, 3), dtype=np.uint8)
    for i, frame in enumerate(frame_ids):
        ok, buf = cv2.imencode(".png", np.roll(base, i, axis=1))
        if not ok:  # pragma: no cover - a 48x64 uint8 array always encodes
            raise ValueError(f"{folder}: cannot encode a PNG")
        atomic_write_bytes(folder / "test" / "rgb" / f"{frame}.png", buf.tobytes())


def synthetic_store(path: Path, n_runs: int, n_queries: int, *, scene_root: Path | None = None,
                    n_scenes: int | None = None, seed: int = 0, n_resamples: int = 1000,
                    code_versions: int = 5) -> SyntheticStore:
    """A results store of ``n_runs`` done runs of ``n_queries`` queries each, written through
    ``ResultStore.record`` exactly as the runner writes (per-query poses, errors, summaries with
    bootstrap intervals), for measuring the store-reading commands and the report at scale.

    Runs are spread over the paper's main methods, ``n_scenes`` scenes (default: up to 10, about 25
    runs per scene) and as many seeds as that takes; each scene's queries share their ground truth,
    each run has its own errors (a per-method accuracy, lognormal spread, 2 % failures) and exact
    summary figures; the bootstrap intervals (the slow part: 0.3 s a run) are computed for the first
    seed of each (method, scene) and stored with every seed of it (no command recomputes them). Finish
    times grow with the run id and the runs span ``code_versions`` commits, so history has a
    timeline. ``scene_root``: also write each scene's query images (48x64 PNG) under
    ``scene_root/<scene>/test/rgb``, and record that folder as the run's scene path (the report's
    thumbnails read them). ``n_resamples`` of the bootstrap: 1000, the scorer's minimum, keeps a
    1,000-run store to about a minute on one core."""
    from scipy.spatial.transform import Rotation

    from scrbench.benchmark.results.store import ResultStore, RunRecord
    from scrbench.benchmark.scoring.bootstrap import summary_intervals
    from scrbench.benchmark.scoring.metrics import summarize
    from scrbench.benchmark.scoring.records import QueryResults
    from scrbench.methods.registry import method_family

    if n_runs < 1 or n_queries < 1:
        raise ValueError(f"a synthetic store needs runs and queries, got {n_runs} x {n_queries}")
    n_scenes = n_scenes or max(1, min(len(STORE_SCENES), round(n_runs / 25)))
    scenes = STORE_SCENES[:n_scenes]
    methods = STORE_METHODS
    per_seed = len(scenes) * len(methods)
    seeds = -(-n_runs // per_seed)
    rng = np.random.default_rng(seed)
    frame_ids = [f"frame-{i:05d}" for i in range(n_queries)]
    ground_truth = {scene: _scene_poses(rng, n_queries) for _, scene in scenes}
    folders: dict[str, Path | None] = {}
    for _, scene in scenes:
        folders[scene] = None
        if scene_root is not None:
            folders[scene] = scene_root / "".join(c if c.isalnum() or c in "-_" else "_" for c in scene)
            _write_query_images(folders[scene], frame_ids, rng)
    intervals: dict[tuple[str, str], dict[str, float]] = {}
    accuracy_m = {m: 0.04 * (1 + i) / 2 for i, m in enumerate(methods)}
    start = 1.7e9
    path = Path(path)
    with ResultStore(path) as store:
        run = 0
        for s in range(seeds):
            for dataset, scene in scenes:
                for method in methods:
                    if run == n_runs:
                        break
                    gt = ground_truth[scene]
                    t_err = rng.lognormal(np.log(accuracy_m[method]), 0.8, n_queries)
                    direction = rng.normal(size=(n_queries, 3))
                    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
                    est = gt.copy()
                    est[:, :3, 3] += direction * t_err[:, None]
                    rot = Rotation.from_rotvec(np.radians(rng.lognormal(0.0, 0.8, (n_queries, 1))) * direction)
                    est[:, :3, :3] = rot.as_matrix() @ gt[:, :3, :3]
                    est[rng.random(n_queries) < 0.02] = np.nan
                    results = QueryResults(frame_ids, est, gt, rng.integers(0, 2000, n_queries),
                                           rng.uniform(0.02, 0.2, n_queries))
                    t_m, r_deg = results.errors()
                    summary = summarize(t_m, r_deg, results.seconds)
                    if (method, scene) not in intervals:
                        intervals[method, scene] = summary_intervals(t_m, r_deg, n_resamples=n_resamples)
                    summary.update(intervals[method, scene])
                    code = f"0.1.{run * code_versions // n_runs}"
                    folder = folders[scene]
                    record = RunRecord(
                        suite=f"paper-{dataset}", method=method, family=method_family(method) or "generic",
                        config={"name": method, "profile": "cpu", "pose_solver": "opencv"},
                        config_hash=hashlib.sha256(f"{method}@{code}".encode()).hexdigest()[:12], scene=scene,
                        dataset=dataset, seed=s, profile="cpu", code_version=code, device="cpu", host="synthetic",
                        backbone="xfeat", started_at=start + 60 * run, finished_at=start + 60 * run + 50,
                        status="done", mapping_s=float(rng.uniform(100, 600)), model_bytes=4 * 2**20,
                        scene_path=None if folder is None else str(folder), scene_fingerprint=f"fp-{scene}")
                    store.record(record, results, summary)
                    run += 1
    return SyntheticStore(path, scene_root, n_runs, n_queries, tuple(s for _, s in scenes), methods, seeds)
