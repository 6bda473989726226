"""Semantic breakdown on a constructed case: predictions are exact for textured cells and displaced for
dynamic ones, so the per-label medians and inlier ratios are known."""

from __future__ import annotations

import cv2
import numpy as np
import pandas as pd
import pytest

from scrbench.benchmark.presentation.semantic import (
    breakdown_figure,
    cell_labels,
    plot_breakdown,
    reprojection_errors_px,
    semantic_breakdown,
)
from scrbench.datasets.labels import Label
from scrbench.datasets.scene import Frame
from scrbench.errors import DataError


def _frame(tmp_path, labels: np.ndarray | None) -> Frame:
    K = np.array([[100.0, 0, 32], [0, 100.0, 24], [0, 0, 1]])
    c2w = np.eye(4)
    c2w[:3, 3] = [1.0, -2.0, 0.5]
    path = None
    if labels is not None:
        path = tmp_path / "labels.png"
        cv2.imwrite(str(path), labels)
    return Frame(id="q", image=tmp_path / "img.png", K=K, cam_to_world=c2w, labels=path)


def _back_project(frame: Frame, pixels: np.ndarray, depth: float) -> np.ndarray:
    rays = np.c_[pixels, np.ones(len(pixels))] @ np.linalg.inv(frame.K).T
    cam = rays * depth
    return cam @ frame.cam_to_world[:3, :3].T + frame.cam_to_world[:3, 3]


def test_exact_points_have_zero_error_and_points_behind_are_inf(tmp_path):
    frame = _frame(tmp_path, None)
    pixels = np.array([[4.0, 4.0], [60.0, 20.0]])
    coords = _back_project(frame, pixels, 5.0)
    assert np.allclose(reprojection_errors_px(coords, pixels, frame), 0.0, atol=1e-9)
    behind = _back_project(frame, pixels, -5.0)
    assert np.isinf(reprojection_errors_px(behind, pixels, frame)).all()


def test_breakdown_per_label(tmp_path):
    labels = np.zeros((48, 64), np.uint8)
    labels[:, 32:] = Label.DYNAMIC
    frame = _frame(tmp_path, labels)
    ys, xs = np.mgrid[0:6, 0:8]
    pixels = np.stack([8.0 * xs + 4, 8.0 * ys + 4], axis=-1).reshape(-1, 2)
    coords = _back_project(frame, pixels, 4.0)
    dynamic = pixels[:, 0] >= 32
    shifted = _back_project(frame, pixels + [25.0, 0.0], 4.0)   # 25 px off
    coords[dynamic] = shifted[dynamic]
    err = reprojection_errors_px(coords, pixels, frame)
    lab = cell_labels(frame, pixels)
    assert (lab[dynamic] == Label.DYNAMIC).all() and (lab[~dynamic] == Label.TEXTURED).all()
    table = semantic_breakdown([err], [lab], threshold_px=10.0).set_index("label")
    assert table.loc["textured", "inlier_pct"] == 100.0
    assert table.loc["dynamic", "inlier_pct"] == 0.0
    assert table.loc["dynamic", "median_reprojection_px"] == pytest.approx(25.0, abs=1e-6)
    assert table.loc["textured", "cells"] == table.loc["dynamic", "cells"] == 24
    png = plot_breakdown(table.reset_index(), tmp_path / "sem.png", "test")
    assert png.stat().st_size > 1000


def test_frame_without_labels_is_a_clear_error(tmp_path):
    with pytest.raises(DataError, match="no label image"):
        cell_labels(_frame(tmp_path, None), np.zeros((1, 2)))


def test_empty_breakdown_is_empty():
    assert semantic_breakdown([], []).equals(pd.DataFrame([]))


def test_coordinate_map_returns_original_image_pixels(tmp_path):
    """A method working at half resolution must hand back cell centres in the frame's own pixels."""
    import torch
    from helpers.methods import TinyBackbone, planar_scene

    from scrbench.methods.common.heads import RegressionHead
    from scrbench.methods.common.inference import coordinate_map

    frame = planar_scene(tmp_path / "wall", n_mapping=1, n_queries=1, size=(64, 96)).queries[0]
    head = RegressionHead(TinyBackbone.feature_dim, 16, 1, torch.zeros(3))
    result = coordinate_map(TinyBackbone(), head, frame, height=32, device="cpu")
    assert result.coords.shape == (4, 6, 3) and result.pixels.shape == (4, 6, 2)
    # resized cell centres are 8 * (cell + 0.5); at half resolution they are twice that in the original
    assert np.allclose(result.pixels[0, :, 0], 2 * (8 * np.arange(6) + 4))
    assert np.allclose(result.pixels[:, 0, 1], 2 * (8 * np.arange(4) + 4))


def test_bar_charts_start_at_zero_on_linear_axes():
    table = pd.DataFrame({"label": ["textured", "dynamic", "sky"], "cells": [10, 5, 3],
                          "median_reprojection_px": [2.0, 40.0, np.inf], "inlier_pct": [90.0, 5.0, 0.0]})
    import matplotlib.pyplot as plt

    fig = breakdown_figure(table, "t")
    try:
        for ax in fig.axes:
            assert ax.get_yscale() == "linear" and ax.get_ylim()[0] == 0.0
        heights = [bar.get_height() for bar in fig.axes[0].patches]
        assert heights == [2.0, 40.0, 0.0]  # an infinite median is no bar, and says so
        assert "inf" in [t.get_text() for t in fig.axes[0].texts]
    finally:
        plt.close(fig)
