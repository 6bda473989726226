"""A store that looks like a finished demo, for the report tests and benchmark (not a test module).

``build_report_store``: every method of the demo suite on two synthetic scenes (query images on disk
in the ACE layout, for thumbnails), some methods with two seeds, EGFS runs carrying a real mask-round
record (written by EGFS's own ``save_round_record``), a failed job, stored ``scrbench bench`` figures.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np

from helpers.store import make_results, make_run
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.metrics import summarize

DEMO_METHODS = ("ace", "ace-quad", "egfs", "egfs-dual", "quantile-q0.3", "quantile-q0.4", "quantile-q0.5",
                "quantile-q0.6", "quantile-q0.7", "egfs-nomask-noconf", "egfs-mask-noconf", "egfs-nomask-conf",
                "egfs-tau5", "egfs-tau15", "egfs-tau20")
SCENES = ("synthetic-outdoor", "synthetic-indoor")
#: Translation noise (m) per method: a spread of accuracies so rankings and curves differ.
NOISE = {m: 0.02 + 0.012 * i for i, m in enumerate(DEMO_METHODS)}


def _seed_of(*parts: object) -> int:
    return int(hashlib.sha256(repr(parts).encode()).hexdigest()[:8], 16)


def write_query_images(scene_dir: Path, n: int, size: tuple[int, int] = (64, 48)) -> None:
    """``<scene>/test/rgb/q0000.png`` ...: the frame ids ``make_results`` uses."""
    rgb = scene_dir / "test" / "rgb"
    rgb.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(len(scene_dir.name))
    w, h = size
    for i in range(n):
        image = np.zeros((h, w, 3), np.uint8)
        image[:] = rng.integers(40, 220, 3)
        cv2.rectangle(image, (i % (w - 8), 4), (i % (w - 8) + 8, h - 4), (255, 255, 255), -1)
        cv2.imwrite(str(rgb / f"q{i:04d}.png"), image)


def write_round_record(path: Path, rounds: int = 2, seed: int = 0) -> Path:
    """A small but genuine EGFS mask-round record (image 48x64, stride 8), as mapping writes it."""
    from scrbench.methods.egfs.method import ImageMasks, save_round_record

    rng = np.random.default_rng(seed)
    image = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    steps = []
    for r in range(rounds):
        errors = rng.lognormal(mean=3.0 - r, sigma=1.0, size=(6, 8)).astype(np.float32)
        errors[0, 0] = np.inf  # an invalid prediction
        prompts = rng.uniform([0, 0], [64, 48], size=(5, 2)).astype(np.float32)
        expanded = rng.random((48, 64)) < 0.6
        refined = expanded & (rng.random((48, 64)) < 0.7)
        confidence = rng.random((6, 8)).astype(np.float32)
        steps.append(ImageMasks(errors, prompts, expanded, refined, confidence))
    path.parent.mkdir(parents=True, exist_ok=True)
    return save_round_record(path, "m0007", image, 8, steps)


def build_report_store(root: Path, methods=DEMO_METHODS, scenes=SCENES, n_queries: int = 20,
                       two_seeds: tuple[str, ...] = ("ace", "egfs"), egfs_records: int = 2, failed: bool = True,
                       bench: bool = True) -> Path:
    """The store file under ``root`` (with ``root/scenes/<scene>`` and ``root/models``); see the module
    docstring. ``egfs_records``: how many EGFS runs keep a mask-round record."""
    root = Path(root)
    store_path = root / "scrbench.sqlite"
    records = 0
    with ResultStore(store_path) as store:
        for scene in scenes:
            scene_dir = root / "scenes" / scene
            write_query_images(scene_dir, n_queries)
            for method in methods:
                for seed in ((0, 1) if method in two_seeds else (0,)):
                    res = make_results(n=n_queries, seed=_seed_of(method, scene, seed) % 10_000,
                                       t_noise_m=NOISE.get(method, 0.05) * (1 + 0.5 * seed),
                                       n_failed=1 + (_seed_of(method, scene) % 3))
                    extra, config = {}, {"name": method, "family": method.split("-")[0],
                                         "config": {"pose_backend": "pycolmap", "seed": seed}}
                    if method.startswith(("egfs", "quantile")):
                        config["config"]["expander"] = "segments"
                        if records < egfs_records and method == "egfs":
                            rec = write_round_record(root / "models" / "demo" / method / scene / f"seed{seed}-h"
                                                     / "egfs_rounds.npz", seed=records)
                            coverage = [{"round": 1, "expanded": {"mean": 0.412, "std": 0.05, "min": 0.3, "max": 0.5},
                                         "refined": {"mean": 0.206, "std": 0.03, "min": 0.1, "max": 0.3}}]
                            extra = {"model_meta": {"picture_record": str(rec), "mask_coverage": coverage}}
                            records += 1
                    run = make_run(method=method, scene=scene, seed=seed, scene_path=str(scene_dir), config=config,
                                   extra=extra, mapping_s=60.0 + 10 * len(method), model_bytes=(4 + seed) * 2**20)
                    store.record(run, res, summarize(*res.errors(), query_seconds=res.seconds))
        if failed:
            store.record(make_run(method="ace", scene=scenes[0], seed=2, status="failed",
                                  error="RuntimeError: mapping diverged (loss is NaN)\nsecond line of detail",
                                  extra={"traceback": "Traceback (most recent call last):\n  ...\nRuntimeError"}),
                         None, None)
        if bench:
            store.record(make_run(method="bench", scene="testhost", suite="bench", dataset="machine", profile="quick",
                                  extra={"info": {"cpu": "test cpu", "threads": 2}}),
                         None, {"trainer_vs_bare_ratio": 0.95, "fill_vs_backbone_ratio": 0.7, "score_1m_s": 0.31,
                                "pose_default_vs_ace_cpp_50pct_ratio": 1.4, "backbone_flops_per_s": 3.2e10})
    return store_path


def compare_stores_with_a_regression(root: Path, n: int = 30, seed: int = 3) -> tuple[Path, Path]:
    """Two one-scene stores (base, new) in which EGFS got much worse and ACE did not."""
    paths = []
    for name, noise in (("base", 0.05), ("new", 0.6)):
        path = root / f"{name}.sqlite"
        with ResultStore(path) as db:
            for method in ("ace", "egfs"):
                res = make_results(n=n, seed=seed, t_noise_m=noise if method == "egfs" else 0.05)
                db.record(make_run(method=method, scene="synthetic-outdoor"), res,
                          summarize(*res.errors(), res.seconds))
        paths.append(path)
    return paths[0], paths[1]


def plot_data(page: str) -> dict[str, dict]:
    """The data of a run page's browser-drawn plots (``report/browser_plots.py``) by kind
    (``cdf``, ``trajectory``), as the page carries it."""
    import json
    import re

    found = re.findall(r'<figure class="plot" data-plot="(\w+)"[^>]*>\s*<script type="application/json" '
                       r'class="plot-data">(.*?)</script>', page, re.S)
    return {kind: json.loads(blob) for kind, blob in found}


def positions(folder: Path, page: str, data: dict) -> dict:
    """The query positions a trajectory's data names, read from the script file its page loads."""
    import json
    import re

    (src,) = re.findall(r'<script src="(data/positions-[^"]+\.js)"></script>', page)
    text = (folder / src).read_text()
    key, blob = re.fullmatch(r'\(window\.scrbenchPositions = window\.scrbenchPositions \|\| \{\}\)\[("[^"]+")\] = '
                             r'(.*);\n', text, re.S).groups()
    assert json.loads(key) == data["positions"]
    return json.loads(blob)
