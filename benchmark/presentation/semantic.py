"""Semantic error analysis (the EGFS paper's motivation): where do SCR predictions go wrong?

For each query with a label image, every predicted cell is reprojected with the ground-truth pose;
per label class (textured, texture-less, dynamic, sky) we report the median reprojection error and
the inlier ratio (error below the pose solver's threshold). Dynamic objects and texture-less walls
should stand out with high errors and low inlier ratios.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from scrbench.datasets.images import load_labels
from scrbench.datasets.labels import LABEL_NAMES
from scrbench.datasets.scene import Frame
from scrbench.errors import DataError
from scrbench.files import atomic_write_text


def reprojection_errors_px(coords: np.ndarray, pixels: np.ndarray, frame: Frame) -> np.ndarray:
    """Euclidean reprojection error (px) of world points under the frame's ground-truth pose; points
    behind the camera get +inf."""
    w2c = frame.world_to_cam
    cam = coords.reshape(-1, 3) @ w2c[:3, :3].T + w2c[:3, 3]
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        proj = cam @ frame.K.T
        uv = proj[:, :2] / proj[:, 2:3]
    err = np.linalg.norm(uv - pixels.reshape(-1, 2), axis=1)
    err[~(z > 1e-6) | ~np.isfinite(err)] = np.inf
    return err


def cell_labels(frame: Frame, pixels: np.ndarray) -> np.ndarray:
    if frame.labels is None:
        raise DataError(frame.image, "frame has no label image (semantic analysis needs labels/)")
    labels = load_labels(frame.labels)
    h, w = labels.shape
    xy = np.rint(pixels.reshape(-1, 2) - 0.5).astype(int)
    xy[:, 0] = np.clip(xy[:, 0], 0, w - 1)
    xy[:, 1] = np.clip(xy[:, 1], 0, h - 1)
    return labels[xy[:, 1], xy[:, 0]]


def semantic_breakdown(errors: Sequence[np.ndarray], labels: Sequence[np.ndarray],
                       threshold_px: float = 10.0) -> pd.DataFrame:
    """Per label class: cell count, median reprojection error (px) and inlier ratio (%)."""
    err = np.concatenate(list(errors)) if errors else np.zeros(0)
    lab = np.concatenate(list(labels)) if labels else np.zeros(0, dtype=np.uint8)
    rows = []
    for value in sorted(np.unique(lab).tolist()):
        e = err[lab == value]
        rows.append({"label": LABEL_NAMES.get(int(value), str(value)), "cells": int(e.size),
                     "median_reprojection_px": float(np.median(e)) if e.size else np.nan,
                     "inlier_pct": float(100.0 * np.mean(e < threshold_px)) if e.size else np.nan})
    return pd.DataFrame(rows)


def analyse(method, model, frames: Sequence[Frame], threshold_px: float = 10.0) -> pd.DataFrame:
    errors, labels = [], []
    for frame in frames:
        prediction = method.predict_coordinates(model, frame)
        errors.append(reprojection_errors_px(prediction.coords, prediction.pixels, frame))
        labels.append(cell_labels(frame, prediction.pixels))
    return semantic_breakdown(errors, labels, threshold_px)


def breakdown_figure(table: pd.DataFrame, title: str):
    """The breakdown as two bar charts (median reprojection error, inlier share) on linear axes that
    start at zero: the bars compare magnitudes, which a log axis or a cut axis would misstate."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 3.4))  # no pyplot: no global figure state, nothing to close
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    colors = {"textured": "#4c72b0", "texture-less": "#dd8452", "dynamic": "#c44e52", "sky": "#8fb5d9"}
    c = [colors.get(label, "#777777") for label in table["label"]]
    finite = table["median_reprojection_px"].replace(np.inf, np.nan)
    bars = axes[0].bar(table["label"], finite.fillna(0.0), color=c)
    axes[0].set_ylabel("median reprojection error (px)")
    axes[0].set_ylim(bottom=0.0)
    for bar, value in zip(bars, table["median_reprojection_px"], strict=True):
        text = "inf" if value == np.inf else ("-" if pd.isna(value) else f"{value:.1f}")
        axes[0].annotate(text, (bar.get_x() + bar.get_width() / 2, bar.get_height()), ha="center", va="bottom",
                         fontsize=8)
    axes[1].bar(table["label"], table["inlier_pct"], color=c)
    axes[1].set_ylabel("inliers (< threshold) %")
    axes[1].set_ylim(0, 100)
    for ax in axes:
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_breakdown(table: pd.DataFrame, out_png: Path, title: str) -> Path:
    from scrbench.files import ensure_folder, save_figure

    ensure_folder(out_png.parent)
    return save_figure(breakdown_figure(table, title), out_png, dpi=120)


# -- the model of a stored run ------------------------------------------------------------------------

#: The breakdown is stored next to the run's model under these names.
BREAKDOWN_CSV = "semantic.csv"
BREAKDOWN_PNG = "semantic.png"


def model_folder(out: Path, run: pd.Series) -> Path:
    """Where the runner wrote a run's model (``runner.model_dir_of``)."""
    from scrbench.benchmark.execution.runner import model_dir_of

    return model_dir_of(out, str(run["suite"]), str(run["method"]), str(run["scene"]), int(run["seed"]),
                        str(run["config_hash"]), str(run.get("scene_fingerprint") or ""))


def _stored_profile(run: pd.Series):
    """The profile a run was made with: its profile by name, with the field values its recorded
    configuration holds (so runs of a suite's ``[profile_overrides]`` come back as they ran)."""
    from scrbench.benchmark.results.provenance import find_in_config
    from scrbench.methods.profiles import field_keys, get_profile

    name = str(run["profile"])
    profile = get_profile(name.removesuffix("+custom"))
    config = run["config"] if isinstance(run["config"], dict) else {}
    stored = find_in_config(config, ("profile",))
    changes = dict(stored) if isinstance(stored, dict) else {}
    backbone = find_in_config(config, ("backbone",))
    if isinstance(backbone, str):
        changes.setdefault("backbone", backbone)
    known = set(field_keys())  # the common fields and every method family's, by the keys they are stored under
    changes = {k: v for k, v in changes.items() if k in known}
    return profile.replace(name=name, **changes) if changes else profile


def run_method(run: pd.Series, device: str | None = None):
    """The method that made ``run``, configured as it was (its configuration hash must match the
    stored one: another scrbench version would analyse another model)."""
    from scrbench.methods.registry import create_method

    method = create_method(str(run["method"]), profile=_stored_profile(run), device=device)
    if method.config_hash != run["config_hash"]:
        raise DataError(None, f"run {int(run['run_id'])} ({run['method']} on {run['scene']}) was made with another "
                              f"configuration than {run['method']!r} at profile {run['profile']!r} has now (another "
                              "scrbench version?); rerun it with `scrbench run`")
    return method


def stored_model(method, run: pd.Series, folder: Path):
    """The ``Model`` of a stored run, rebuilt from its folder and its recorded ``model_meta``."""
    from scrbench.methods.base import Model
    from scrbench.methods.common.scr_method import HEAD_FILE

    if not folder.is_dir():
        raise DataError(folder, f"model folder of run {int(run['run_id'])} not found (outputs moved or deleted? "
                                "give the run's --out, or rerun it)")
    head = folder / HEAD_FILE
    if not head.is_file():
        raise DataError(folder, f"no {HEAD_FILE} in the model of run {int(run['run_id'])}: the semantic analysis "
                                "needs a single-head SCR method (ace, egfs and its variants)")
    meta = run["extra"].get("model_meta", {}) if isinstance(run["extra"], dict) else {}
    return Model(files=[head], meta=dict(meta), seed=int(run["seed"]))


def analyse_run(run: pd.Series, out: Path, threshold_px: float = 10.0, device: str | None = None,
                frames: Sequence[Frame] | None = None) -> tuple[pd.DataFrame, Path]:
    """The breakdown of a stored run's own model on its scene's queries, written next to the model
    (``semantic.csv`` and ``semantic.png``); returns it and the model folder."""
    from scrbench.datasets.loader import load_scene

    folder = model_folder(out, run)
    method = run_method(run, device)
    model = stored_model(method, run, folder)
    if frames is None:
        if not run.get("scene_path"):
            raise DataError(None, f"run {int(run['run_id'])} recorded no scene path")
        frames = load_scene(run["scene_path"]).queries
    try:
        table = analyse(method, model, frames, threshold_px)
    except NotImplementedError as exc:
        raise DataError(None, str(exc)) from None
    table.insert(0, "threshold_px", float(threshold_px))
    atomic_write_text(folder / BREAKDOWN_CSV, table.to_csv(index=False))
    plot_breakdown(table, folder / BREAKDOWN_PNG, f"{run['method']} on {run['scene']} (seed {int(run['seed'])}, "
                                                  f"run {int(run['run_id'])}): errors by label")
    return table, folder
