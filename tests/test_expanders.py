"""Mask expanders: segments (weight-free), points, and sam-onnx with tiny ONNX models built here that
have the input/output names and shapes of the EfficientViT-SAM and original SAM exports."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers.onnx_models import (
    build_efficientvit_decoder,
    build_encoder,
    build_sam_decoder,
    disc_expected,
)

from scrbench.errors import DataError, ScrbenchError
from scrbench.methods.egfs.expanders import available_expanders, create_expander
from scrbench.methods.egfs.expanders.segments import merge_regions, slic_lab


def two_region_image(h: int = 96, w: int = 128, seed: int = 0) -> np.ndarray:
    """Left half dark red, right half light blue, with mild noise: two obvious segments."""
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w, 3), dtype=np.float32)
    img[:, : w // 2] = (150, 30, 30)
    img[:, w // 2:] = (60, 160, 230)
    img += rng.normal(0, 4, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


# -- segments / points ---------------------------------------------------------------------------

def test_registry_lists_backends_and_rejects_unknown():
    assert {"segments", "points", "sam-onnx"} <= set(available_expanders())
    with pytest.raises(ScrbenchError, match="unknown mask expander"):
        create_expander("nope")
    with pytest.raises(ScrbenchError, match="bad options"):
        create_expander("segments", wrong_option=1)


def test_slic_gives_compact_ids_near_requested_count():
    img = two_region_image(120, 160)
    labels = slic_lab(img, n_segments=100)
    assert labels.shape == (120, 160) and labels.dtype == np.int32
    ids = np.unique(labels)
    assert ids[0] == 0 and ids[-1] == len(ids) - 1
    assert 60 <= len(ids) <= 130
    # Superpixels follow the colour edge at x = 80: almost none of their pixels lie across it.
    for i in ids:
        xs = np.nonzero(labels == i)[1]
        left = (xs < 80).mean()
        assert min(left, 1 - left) < 0.05, (i, left)


def test_merge_joins_uniform_regions_and_keeps_the_edge():
    img = two_region_image(120, 160)
    merged = merge_regions(img, slic_lab(img, n_segments=100), scale=30.0)
    assert len(np.unique(merged)) <= 4
    assert merged[60, 20] != merged[60, 140]


def test_segments_mask_follows_the_region_of_the_prompts():
    img = two_region_image()
    exp = create_expander("segments", n_segments=60)
    mask = exp.expand(img, np.array([[10.5, 20.5], [30.5, 70.5]]))
    assert mask.shape == img.shape[:2] and mask.dtype == bool
    left, right = mask[:, :60].mean(), mask[:, 68:].mean()
    assert left > 0.9 and right < 0.05
    both = exp.expand(img, np.array([[10.5, 20.5], [110.5, 20.5]]))
    assert both.mean() > 0.95


def test_segments_without_merging_stays_local_and_gray_works():
    img = two_region_image()
    exp = create_expander("segments", n_segments=150, merge_scale=0.0)
    mask = exp.expand(img[:, :, 0], np.array([[20.0, 20.0]]))
    assert 0 < mask.mean() < 0.1
    assert mask[20, 20]


def test_segments_min_prompts_and_empty_prompts():
    img = two_region_image()
    exp = create_expander("segments", n_segments=60, min_prompts=2)
    assert not exp.expand(img, np.array([[10.0, 10.0]])).any()
    assert exp.expand(img, np.array([[10.0, 10.0], [20.0, 30.0]])).any()
    assert not exp.expand(img, np.zeros((0, 2))).any()


def test_segments_caches_the_segmentation():
    img = two_region_image()
    exp = create_expander("segments")
    exp.expand(img, np.array([[5.0, 5.0]]))
    exp.expand(img, np.array([[100.0, 5.0]]))
    assert exp._cache.misses == 1 and exp._cache.hits == 1


def test_points_expander_is_a_disc_per_prompt():
    img = np.zeros((40, 50), dtype=np.uint8)
    mask = create_expander("points", radius=3).expand(img, np.array([[10.5, 10.5], [40.5, 30.5]]))
    assert mask[10, 10] and mask[30, 40] and mask[10, 13] and not mask[10, 15]
    ys, xs = np.mgrid[0:40, 0:50]
    dist = np.minimum(np.hypot(xs - 10, ys - 10), np.hypot(xs - 40, ys - 30))
    assert mask[dist <= 3].all() and not mask[dist > 4].any()


def test_bad_inputs_are_one_line_errors():
    exp = create_expander("points")
    with pytest.raises(ScrbenchError, match="uint8"):
        exp.expand(np.zeros((4, 4), np.float32), np.zeros((1, 2)))
    with pytest.raises(ScrbenchError, match="shape"):
        exp.expand(np.zeros((4, 4, 2), np.uint8), np.zeros((1, 2)))
    with pytest.raises(ScrbenchError, match="NaN"):
        exp.expand(np.zeros((4, 4), np.uint8), np.array([[np.nan, 1.0]]))


@pytest.fixture()
def efficientvit(tmp_path: Path) -> tuple[Path, Path]:
    return build_encoder(tmp_path / "enc.onnx"), build_efficientvit_decoder(tmp_path / "dec.onnx")


def test_sam_onnx_efficientvit_union_of_prompt_discs(efficientvit):
    enc, dec = efficientvit
    exp = create_expander("sam-onnx", encoder=enc, decoder=dec, batch_size=2, prompts="union")
    assert exp.variant == "efficientvit" and exp.encoder_size == 64
    img = two_region_image(96, 128)
    pts = np.array([[20.0, 30.0], [100.0, 70.0], [64.0, 10.0]])
    mask = exp.expand(img, pts)
    expected = disc_expected(img.shape[:2], pts)
    # The low-res 16x16 grid (one cell = 8 px here) blurs the disc edge by about a cell.
    agree = (mask == expected).mean()
    assert agree > 0.93, agree
    assert mask[30, 20] and mask[70, 100] and not mask[90, 10]
    assert exp.decoder_runs == 2  # 3 prompts in batches of 2
    exp.expand(img, pts[:1])
    assert exp.encoder_runs == 1  # the embedding is computed once per image


def test_sam_onnx_max_prompts_and_new_image(efficientvit):
    enc, dec = efficientvit
    exp = create_expander("sam-onnx", encoder=enc, decoder=dec, max_prompts=1, prompts="union")
    img = two_region_image(96, 128)
    mask = exp.expand(img, np.array([[20.0, 30.0], [100.0, 70.0]]))
    assert mask[30, 20] and not mask[70, 100]
    exp.expand(two_region_image(96, 128, seed=1), np.array([[20.0, 30.0]]))
    assert exp.encoder_runs == 2


def test_sam_onnx_original_export(tmp_path: Path):
    enc = build_encoder(tmp_path / "enc.onnx")
    dec = build_sam_decoder(tmp_path / "sam_dec.onnx")
    exp = create_expander("sam-onnx", encoder=enc, decoder=dec, prompts="union")
    assert exp.variant == "sam"
    img = two_region_image(90, 120)
    pts = np.array([[30.0, 40.0], [90.0, 20.0]])
    mask = exp.expand(img, pts)
    assert (mask == disc_expected(img.shape[:2], pts)).mean() > 0.99
    assert exp.decoder_runs == 2  # batch axis fixed at 1: one run per prompt


@pytest.mark.parametrize("decoder", ["efficientvit", "sam"])
def test_sam_onnx_prompt_modes_give_different_coverage(tmp_path: Path, decoder):
    """The tiny decoders draw a disc around a query's first point, so the modes are told apart by
    their coverage: joint (one query, one disc), clusters (one disc per group), union (one per prompt)."""
    enc = build_encoder(tmp_path / "enc.onnx")
    dec = (build_efficientvit_decoder if decoder == "efficientvit" else build_sam_decoder)(tmp_path / "dec.onnx")
    img = two_region_image(96, 128)
    # three tight groups of prompts, best first inside each: (20, 30), (100, 70), (64, 10)
    pts = np.array([[20.0, 30.0], [100.0, 70.0], [64.0, 10.0], [22.0, 31.0], [101.0, 72.0], [62.0, 12.0]])
    coverage, runs = {}, {}
    for mode in ("joint", "clusters", "union"):
        exp = create_expander("sam-onnx", encoder=enc, decoder=dec, prompts=mode, clusters=3)
        mask = exp.expand(img, pts)
        coverage[mode], runs[mode] = mask.mean(), exp.decoder_runs
        if mode == "joint":
            assert (mask == disc_expected(img.shape[:2], pts[:1])).mean() > 0.93
        else:  # a disc around each group's best prompt, or each prompt: the same three places here
            assert (mask == disc_expected(img.shape[:2], pts)).mean() > 0.93
    assert coverage["joint"] < 0.5 * coverage["clusters"]
    assert coverage["clusters"] == pytest.approx(coverage["union"], abs=0.02)
    assert runs["joint"] == 1 and runs["clusters"] == (1 if decoder == "efficientvit" else 3)
    assert create_expander("sam-onnx", encoder=enc, decoder=dec).prompts == "joint"  # the default
    with pytest.raises(ScrbenchError, match="unknown prompts mode 'all'"):
        create_expander("sam-onnx", encoder=enc, decoder=dec, prompts="all")


def test_sam_onnx_clusters_pad_short_groups_and_are_seeded(tmp_path: Path, efficientvit):
    enc, dec = efficientvit
    exp = create_expander("sam-onnx", encoder=enc, decoder=dec, prompts="clusters", clusters=2)
    coords = np.array([[10.0, 10.0], [500.0, 500.0], [12.0, 11.0], [11.0, 14.0]], np.float32)
    queries, labels = exp._queries(coords)
    assert queries.shape == (2, 3, 2) and sorted((labels == 1).sum(1).tolist()) == [1, 3]
    assert set(np.unique(labels)) == {-1.0, 1.0}
    again = exp._queries(coords)
    assert np.array_equal(again[0], queries) and np.array_equal(again[1], labels)


def test_sam_onnx_wrong_files_name_the_expected_inputs(tmp_path: Path, efficientvit):
    enc, dec = efficientvit
    wrong = build_efficientvit_decoder(tmp_path / "wrong.onnx", input_names=("embeddings", "coords", "labels"))
    with pytest.raises(DataError, match=r"wrong\.onnx.*expected efficientvit: image_embeddings, point_coords"):
        create_expander("sam-onnx", encoder=enc, decoder=wrong)
    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"not a model")
    with pytest.raises(DataError, match="cannot load the SAM decoder"):
        create_expander("sam-onnx", encoder=enc, decoder=garbage)
    with pytest.raises(DataError, match="not found"):
        create_expander("sam-onnx", encoder=tmp_path / "missing.onnx", decoder=dec)
    two_inputs = build_encoder(tmp_path / "enc2.onnx", inputs=2)
    with pytest.raises(DataError, match=r"expected e\.g\. input_image \(1, 3, 512, 512\)"):
        create_expander("sam-onnx", encoder=two_inputs, decoder=dec)
    with pytest.raises(DataError, match="not the sam export"):
        create_expander("sam-onnx", encoder=enc, decoder=dec, variant="sam")


def test_sam_onnx_needs_model_files(monkeypatch):
    monkeypatch.delenv("SCRBENCH_SAM_ENCODER", raising=False)
    monkeypatch.delenv("SCRBENCH_SAM_DECODER", raising=False)
    with pytest.raises(ScrbenchError, match="needs encoder= and decoder="):
        create_expander("sam-onnx")
