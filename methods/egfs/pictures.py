"""Pictures of EGFS at work (matplotlib, Agg, PNG).

``plot_mask_rounds``: for one mapping image, a row per mask round: the error map under the
ground-truth pose with its prompts, the expanded mask and the confidence-refined mask (the paper's
mask-refinement figure). ``plot_confidence``: a query's confidence map and the cells kept at inference.

``mask_round_panels`` and ``confidence_panels`` give the same pictures as separate RGB images with
captions, composed without a figure (milliseconds each), for pages that lay them out and caption
them in HTML (the benchmark's report); ``ERROR_CMAP`` / ``CONFIDENCE_CMAP`` are their colour scales.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

from scrbench.files import ensure_folder, save_figure
from scrbench.methods.egfs.masks import cells_to_pixels, confidence_threshold

#: Error colour scale (px, logarithmic): from 1 px to ACE's 1000 px validity limit; the inlier
#: threshold (10 px) sits in the middle, so early rounds (errors of hundreds of px) still show structure.
ERROR_RANGE = (1.0, 1000.0)
ERROR_CMAP = "magma_r"
CONFIDENCE_CMAP = "viridis"


def _overlay(ax: Any, image: np.ndarray, mask: np.ndarray, title: str) -> None:
    ax.imshow(image)
    shade = np.zeros((*mask.shape, 4))
    shade[~mask] = (0, 0, 0, 0.65)
    ax.imshow(shade)
    ax.set_title(f"{title} ({mask.mean():.0%} kept)", fontsize=9)
    ax.axis("off")



def _figure(figsize: tuple[float, float]) -> Figure:
    """A figure on the Agg canvas (no pyplot: no global figure state, nothing to close)."""
    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | Path) -> Path:
    fig.tight_layout()
    path = Path(path)
    ensure_folder(path.parent)
    return save_figure(fig, path, dpi=110)


def _blend(image: np.ndarray, rgba: np.ndarray, alpha: float) -> np.ndarray:
    rgb = image if image.ndim == 3 else np.repeat(image[..., None], 3, axis=2)
    out = (1 - alpha) * rgb.astype(np.float32) + alpha * 255.0 * rgba[..., :3]
    return np.clip(out, 0, 255).astype(np.uint8)


def _shade(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The image with the pixels outside ``mask`` darkened (as ``_overlay`` draws them)."""
    rgb = image if image.ndim == 3 else np.repeat(image[..., None], 3, axis=2)
    out = rgb.astype(np.float32)
    out[~mask] *= 0.35
    return out.astype(np.uint8)


def mask_round_panels(record: dict[str, Any]) -> list[list[tuple[np.ndarray, str]]]:
    """Per round, three (RGB uint8 image, caption) panels: the error map (``ERROR_CMAP``, log scale over
    ``ERROR_RANGE``) with its prompts as green dots, the expanded mask, the confidence-refined mask."""

    image, stride = record["image"], record["stride"]
    lo, hi = ERROR_RANGE
    cmap = matplotlib.colormaps[ERROR_CMAP]
    rows = []
    for r, step in enumerate(record["rounds"]):
        errors = np.clip(np.where(np.isfinite(step["errors"]), step["errors"], hi), lo, hi)
        err_px = cells_to_pixels(errors, image.shape[:2], stride)
        error_panel = np.ascontiguousarray(_blend(image, cmap(LogNorm(lo, hi)(err_px)), 0.7))
        radius = max(1, round(min(image.shape[:2]) / 120))
        for x, y in np.asarray(step["prompts"]).reshape(-1, 2):
            cv2.circle(error_panel, (int(np.rint(x)), int(np.rint(y))), radius, (0, 255, 0), -1)
        rows.append([
            (error_panel, f"round {r + 1}: reprojection error, {len(step['prompts'])} prompts"),
            (_shade(image, step["expanded"]), f"expanded mask ({step['expanded'].mean():.0%} kept)"),
            (_shade(image, step["refined"]), f"refined by confidence ({step['refined'].mean():.0%} kept)"),
        ])
    return rows


def confidence_panels(image: np.ndarray, confidence: np.ndarray, stride: int = 8,
                      quantile: float = 0.5) -> list[tuple[np.ndarray, str]]:
    """(RGB uint8 image, caption) of a confidence map over its image (``CONFIDENCE_CMAP``, 0..1) and
    of the cells kept for PnP (above the ``quantile`` confidence), as ``plot_confidence`` draws them."""
    conf_px = cells_to_pixels(confidence, image.shape[:2], stride)
    kept = cells_to_pixels(confidence > confidence_threshold(confidence, quantile), image.shape[:2], stride)
    cmap = matplotlib.colormaps[CONFIDENCE_CMAP]
    return [(_blend(image, cmap(np.clip(conf_px, 0.0, 1.0)), 0.75), "confidence (0 to 1)"),
            (_shade(image, kept), f"cells used for PnP ({kept.mean():.0%})")]

def plot_mask_rounds(record: dict[str, Any], path: str | Path, title: str | None = None) -> Path:
    """``record`` as ``methods.egfs.method.load_round_record`` returns it."""
    rounds = record["rounds"]
    image = record["image"]
    stride = record["stride"]
    n = max(1, len(rounds))
    fig = _figure((11, 2.9 * n))
    axes = fig.subplots(n, 3, squeeze=False)
    for r, step in enumerate(rounds):
        lo, hi = ERROR_RANGE
        errors = np.clip(np.where(np.isfinite(step["errors"]), step["errors"], hi), lo, hi)
        err_px = cells_to_pixels(errors, image.shape[:2], stride)
        ax = axes[r, 0]
        ax.imshow(image)
        im = ax.imshow(err_px, cmap="magma_r", norm=LogNorm(lo, hi), alpha=0.7)
        if len(step["prompts"]):
            ax.scatter(step["prompts"][:, 0], step["prompts"][:, 1], s=6, c="lime", edgecolors="none")
        ax.set_title(f"round {r + 1}: error map, {len(step['prompts'])} prompts", fontsize=9)
        ax.axis("off")
        fig.colorbar(im, ax=ax, fraction=0.035, label="reprojection error (px)")
        _overlay(axes[r, 1], image, step["expanded"], "expanded mask")
        _overlay(axes[r, 2], image, step["refined"], "refined by confidence")
    fig.suptitle(title or f"EGFS masks of mapping frame {record['frame_id']}", fontsize=10)
    return _save(fig, path)


def plot_confidence(image: np.ndarray, confidence: np.ndarray, path: str | Path, stride: int = 8,
                    quantile: float = 0.5, title: str = "query confidence") -> Path:
    """The confidence map over the image, and the cells kept at inference (above the quantile)."""
    conf_px = cells_to_pixels(confidence, image.shape[:2], stride)
    kept = cells_to_pixels(confidence > confidence_threshold(confidence, quantile), image.shape[:2], stride)
    fig = _figure((9, 3.2))
    axes = fig.subplots(1, 2)
    axes[0].imshow(image)
    im = axes[0].imshow(conf_px, cmap="viridis", vmin=0, vmax=1, alpha=0.75)
    axes[0].set_title(title, fontsize=9)
    axes[0].axis("off")
    fig.colorbar(im, ax=axes[0], fraction=0.035)
    _overlay(axes[1], image, kept, "cells used for PnP")
    return _save(fig, path)
