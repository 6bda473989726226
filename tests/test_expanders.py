"""Mask expanders: segments (weight-free), points, and sam-onnx with tiny ONNX models built here that
have the input/output names and shapes of the EfficientViT-SAM and original SAM exports."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from datasets.errors import DataError, ScrbenchError
from methods.egfs.expanders import available_expanders, create_expander
from methods.egfs.expanders.segments import merge_regions, slic_lab

onnx = pytest.importorskip("onnx")
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

OPSET = [helper.make_opsetid("", 17)]
RADIUS = 100.0  # disc radius of the tiny decoders, in the 1024-long-side prompt frame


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


# -- tiny SAM exports ----------------------------------------------------------------------------

def _const(name: str, value: np.ndarray) -> onnx.NodeProto:
    return helper.make_node("Constant", [], [name], value=numpy_helper.from_array(np.asarray(value), name))


def _first_point(nodes: list, coords: str) -> None:
    """px, py of each query's first point, reshaped to (B, 1, 1, 1)."""
    nodes += [
        _const("i0", np.array(0, np.int64)), _const("i1", np.array(1, np.int64)),
        _const("shape_b111", np.array([-1, 1, 1, 1], np.int64)),
        helper.make_node("Gather", [coords, "i0"], ["p0"], axis=1),          # (B, 2)
        helper.make_node("Gather", ["p0", "i0"], ["px_flat"], axis=1),       # (B,)
        helper.make_node("Gather", ["p0", "i1"], ["py_flat"], axis=1),
        helper.make_node("Reshape", ["px_flat", "shape_b111"], ["px"]),
        helper.make_node("Reshape", ["py_flat", "shape_b111"], ["py"]),
    ]


def _disc(nodes: list, gx: str, gy: str, out: str) -> None:
    nodes += [
        _const("r2", np.array(RADIUS ** 2, np.float32)),
        helper.make_node("Sub", [gx, "px"], ["dx"]), helper.make_node("Sub", [gy, "py"], ["dy"]),
        helper.make_node("Mul", ["dx", "dx"], ["dx2"]), helper.make_node("Mul", ["dy", "dy"], ["dy2"]),
        helper.make_node("Add", ["dx2", "dy2"], ["d2"]), helper.make_node("Sub", ["r2", "d2"], [out]),
    ]


def build_encoder(path: Path, size: int = 64, inputs: int = 1) -> Path:
    """input_image (1, 3, S, S) -> image_embeddings (1, 3, S/4, S/4) by 4x4 average pooling."""
    names = ["input_image"] + [f"extra{i}" for i in range(inputs - 1)]
    graph = helper.make_graph(
        [helper.make_node("AveragePool", ["input_image"], ["image_embeddings"], kernel_shape=[4, 4],
                          strides=[4, 4])],
        "enc", [helper.make_tensor_value_info(n, TensorProto.FLOAT, [1, 3, size, size]) for n in names],
        [helper.make_tensor_value_info("image_embeddings", TensorProto.FLOAT, [1, 3, size // 4, size // 4])])
    onnx.save(helper.make_model(graph, opset_imports=OPSET), path)
    return path


def build_efficientvit_decoder(path: Path, side: int = 16, input_names: tuple[str, ...] | None = None) -> Path:
    """EfficientViT-SAM's decoder signature. Mask 0: a disc of RADIUS around the query's first point
    (in the 1024 prompt frame, sampled on a side x side low-res grid); mask 1: everything; IoU says
    mask 0 is the better one."""
    cell = 1024.0 / side
    centers = ((np.arange(side) + 0.5) * cell).astype(np.float32)
    nodes: list = [_const("gx", centers.reshape(1, 1, 1, side)), _const("gy", centers.reshape(1, 1, side, 1))]
    _first_point(nodes, "point_coords")
    _disc(nodes, "gx", "gy", "disc")
    nodes += [
        helper.make_node("ReduceMean", ["image_embeddings"], ["emb_mean"], keepdims=1),
        _const("zero", np.array(0.0, np.float32)), _const("big", np.array(1000.0, np.float32)),
        helper.make_node("Mul", ["emb_mean", "zero"], ["emb0"]),
        helper.make_node("Add", ["disc", "emb0"], ["m0"]),
        helper.make_node("Mul", ["disc", "zero"], ["z"]), helper.make_node("Add", ["z", "big"], ["m1"]),
        helper.make_node("Concat", ["m0", "m1"], ["masks"], axis=1),
        _const("iou_c", np.array([[0.9, 0.1]], np.float32)), _const("shape_b1", np.array([-1, 1], np.int64)),
        helper.make_node("Reshape", ["px", "shape_b1"], ["pxb"]),
        helper.make_node("Mul", ["pxb", "zero"], ["pxz"]),
        helper.make_node("Add", ["pxz", "iou_c"], ["iou_predictions"]),
    ]
    names = input_names or ("image_embeddings", "point_coords", "point_labels")
    shapes = {"image_embeddings": [1, 3, 16, 16], "point_coords": ["B", "N", 2], "point_labels": ["B", "N"]}
    inputs = [helper.make_tensor_value_info(n, TensorProto.FLOAT, shape)
              for n, shape in zip(names, shapes.values(), strict=True)]
    if input_names is not None:  # a wrong export: rename the graph's inputs
        nodes = [helper.make_node("Identity", [n], [m]) for n, m in zip(names, shapes, strict=False)] + nodes
    graph = helper.make_graph(nodes, "dec", inputs, [
        helper.make_tensor_value_info("masks", TensorProto.FLOAT, ["B", 2, side, side]),
        helper.make_tensor_value_info("iou_predictions", TensorProto.FLOAT, ["B", 2])])
    onnx.save(helper.make_model(graph, opset_imports=OPSET), path)
    return path


def build_sam_decoder(path: Path) -> Path:
    """The original SAM export's signature (batch 1, masks at orig_im_size). Mask: a disc of RADIUS
    (prompt frame) around the first point, rendered at the original image size."""
    nodes: list = []
    _first_point(nodes, "point_coords")
    nodes += [
        _const("half", np.array(0.5, np.float32)), _const("zero_f", np.array(0.0, np.float32)),
        _const("one_f", np.array(1.0, np.float32)), _const("k1024", np.array(1024.0, np.float32)),
        _const("i0b", np.array([0], np.int64)), _const("i1b", np.array([1], np.int64)),
        helper.make_node("ReduceMax", ["orig_im_size"], ["long"], keepdims=0),
        helper.make_node("Div", ["k1024", "long"], ["scale"]),               # prompt frame / pixels
        helper.make_node("Gather", ["orig_im_size", "i0b"], ["H"], axis=0),
        helper.make_node("Gather", ["orig_im_size", "i1b"], ["W"], axis=0),
        helper.make_node("Squeeze", ["H"], ["Hs"]), helper.make_node("Squeeze", ["W"], ["Ws"]),
        helper.make_node("Range", ["zero_f", "Hs", "one_f"], ["ry"]),
        helper.make_node("Range", ["zero_f", "Ws", "one_f"], ["rx"]),
        helper.make_node("Add", ["ry", "half"], ["ryc"]), helper.make_node("Add", ["rx", "half"], ["rxc"]),
        helper.make_node("Mul", ["ryc", "scale"], ["ys"]), helper.make_node("Mul", ["rxc", "scale"], ["xs"]),
        _const("shape_y", np.array([1, 1, -1, 1], np.int64)), _const("shape_x", np.array([1, 1, 1, -1], np.int64)),
        helper.make_node("Reshape", ["ys", "shape_y"], ["gy"]),
        helper.make_node("Reshape", ["xs", "shape_x"], ["gx"]),
    ]
    _disc(nodes, "gx", "gy", "masks")
    nodes += [
        _const("iou", np.array([[0.9]], np.float32)),
        helper.make_node("Identity", ["iou"], ["iou_predictions"]),
        helper.make_node("AveragePool", ["mask_input"], ["low_res_masks"], kernel_shape=[1, 1]),
    ]
    f = TensorProto.FLOAT
    graph = helper.make_graph(nodes, "sam", [
        helper.make_tensor_value_info("image_embeddings", f, [1, 3, 16, 16]),
        helper.make_tensor_value_info("point_coords", f, [1, "N", 2]),
        helper.make_tensor_value_info("point_labels", f, [1, "N"]),
        helper.make_tensor_value_info("mask_input", f, [1, 1, 256, 256]),
        helper.make_tensor_value_info("has_mask_input", f, [1]),
        helper.make_tensor_value_info("orig_im_size", f, [2]),
    ], [helper.make_tensor_value_info("masks", f, [1, 1, "H", "W"]),
        helper.make_tensor_value_info("iou_predictions", f, [1, 1]),
        helper.make_tensor_value_info("low_res_masks", f, [1, 1, 256, 256])])
    onnx.save(helper.make_model(graph, opset_imports=OPSET), path)
    return path


def disc_expected(shape: tuple[int, int], points: np.ndarray) -> np.ndarray:
    h, w = shape
    scale = 1024.0 / max(h, w)
    ys, xs = np.mgrid[0:h, 0:w] + 0.5
    out = np.zeros(shape, bool)
    for x, y in points:
        out |= ((xs - x) * scale) ** 2 + ((ys - y) * scale) ** 2 < RADIUS ** 2
    return out


@pytest.fixture()
def efficientvit(tmp_path: Path) -> tuple[Path, Path]:
    return build_encoder(tmp_path / "enc.onnx"), build_efficientvit_decoder(tmp_path / "dec.onnx")


def test_sam_onnx_efficientvit_union_of_prompt_discs(efficientvit):
    enc, dec = efficientvit
    exp = create_expander("sam-onnx", encoder=enc, decoder=dec, batch_size=2)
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
    exp = create_expander("sam-onnx", encoder=enc, decoder=dec, max_prompts=1)
    img = two_region_image(96, 128)
    mask = exp.expand(img, np.array([[20.0, 30.0], [100.0, 70.0]]))
    assert mask[30, 20] and not mask[70, 100]
    exp.expand(two_region_image(96, 128, seed=1), np.array([[20.0, 30.0]]))
    assert exp.encoder_runs == 2


def test_sam_onnx_original_export(tmp_path: Path):
    enc = build_encoder(tmp_path / "enc.onnx")
    dec = build_sam_decoder(tmp_path / "sam_dec.onnx")
    exp = create_expander("sam-onnx", encoder=enc, decoder=dec)
    assert exp.variant == "sam"
    img = two_region_image(90, 120)
    pts = np.array([[30.0, 40.0], [90.0, 20.0]])
    mask = exp.expand(img, pts)
    assert (mask == disc_expected(img.shape[:2], pts)).mean() > 0.99
    assert exp.decoder_runs == 2  # batch axis fixed at 1: one run per prompt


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
