"""EGFS as a method: variants as configurations, rounds, masks feeding the buffer, inference filter.

Runs on a tiny synthetic scene (96 x 72 images, 8 mapping frames) with a tiny profile, so the whole
module takes seconds; the real-size claims are in the slow end-to-end test and the benchmark."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers.profiles import TINY as TINY_PROFILE

from scrbench.errors import ScrbenchError
from scrbench.methods.common.ensemble import EnsembleMethod
from scrbench.methods.common.heads import RegressionHead
from scrbench.methods.common.pose_solver import PoseSolver
from scrbench.methods.egfs import VARIANTS, EgfsMethod, create_egfs
from scrbench.methods.egfs import method as egfs_method
from scrbench.methods.egfs.confidence import ConfidenceHead, load_confidence_head
from scrbench.methods.egfs.method import EgfsConfig, load_round_record
from scrbench.methods.egfs.pictures import plot_confidence, plot_mask_rounds
from scrbench.methods.registry import available_methods, create_method

TINY = TINY_PROFILE.replace(buffer_size=320, samples_per_image=16, batch_size=80, head_blocks=1)


@pytest.fixture(scope="module")
def fill_calls():
    return []


@pytest.fixture(scope="module")
def egfs_run(tiny_scene, tmp_path_factory, fill_calls):
    torch.set_num_threads(2)
    original = egfs_method.fill_buffer

    def recording_fill(frames, backbone, profile, device, seed, masks=None, **kw):
        fill_calls.append(None if masks is None else {i: m.copy() for i, m in masks.items()})
        return original(frames, backbone, profile, device, seed, masks=masks, **kw)

    egfs_method.fill_buffer = recording_fill
    try:
        method = create_egfs(TINY, name="egfs")
        workdir = tmp_path_factory.mktemp("egfs")
        model = method.map(tiny_scene, workdir, progress=False)
    finally:
        egfs_method.fill_buffer = original
    return method, model, workdir


def test_every_variant_is_a_registered_configuration():
    names = available_methods()
    expected = {"egfs", "egfs-dual", "egfs-mask-noconf", "egfs-nomask-conf", "egfs-nomask-noconf",
                "egfs-tau5", "egfs-tau15", "egfs-tau20", *(f"quantile-q0.{i}" for i in range(3, 8)),
                *(f"quantile-conf-q0.{i}" for i in range(3, 8))}
    assert expected <= set(names) and expected == set(VARIANTS)
    assert "egfs-sam" not in names  # the profile decides the expander, not a method name
    hashes = set()
    for name in sorted(expected):
        m = create_method(name, TINY)
        assert isinstance(m, (EgfsMethod, EnsembleMethod)) and m.name == name
        assert isinstance(m.member.config if isinstance(m, EnsembleMethod) else m.config, EgfsConfig)
        hashes.add(m.config_hash)
    assert len(hashes) == len(expected)
    assert create_method("egfs", TINY).config.tau == pytest.approx(0.10)
    assert create_method("egfs-tau20", TINY).config.tau == pytest.approx(0.20)
    # the default reading of the quantile baselines: ACE in EGFS's rounds on the quantile mask
    q = create_method("quantile-q0.4", TINY)
    assert q.config.mask_source == "quantile" and q.config.quantile == 0.4 and not q.config.confidence
    assert q.head_class is RegressionHead and not q.uses_trunk and not q.config.uses_expander
    # the other reading: EGFS with only the mask source replaced
    qc = create_method("quantile-conf-q0.4", TINY).config
    assert qc.mask_source == "quantile" and qc.quantile == 0.4 and qc.confidence and qc.refine_masks
    dual = create_method("egfs-dual", TINY)
    assert isinstance(dual, EnsembleMethod) and dual.n_heads == 2


def test_an_unused_expander_changes_no_hash():
    """The quantile baselines and the no-mask ablation never expand: the profile's expander is not theirs."""
    for name in ("quantile-q0.5", "quantile-conf-q0.5", "egfs-nomask-conf"):
        a = create_method(name, TINY).config_hash
        assert a == create_method(name, TINY.replace(mask_expander="points")).config_hash, name
        assert create_method(name, TINY).provenance()["expander"] is None
    points = TINY.replace(mask_expander="points")
    assert create_method("egfs", TINY).config_hash != create_method("egfs", points).config_hash


def test_rounds_follow_the_profile_and_config():
    paper = create_egfs("paper").config
    assert paper.rounds() == [5, 5, 5, 5] and paper.loss_alpha == 10.0
    assert create_egfs("cpu").config.rounds() == [30, 30, 30, 30]   # 120 epochs in rounds of 30
    assert create_egfs("quick").config.rounds() == [5, 5, 5, 5]
    assert create_egfs(TINY, epochs=7, round_epochs=3).config.rounds() == [3, 3, 1]
    with pytest.raises(ScrbenchError, match="mask_source"):
        create_egfs(TINY, mask_source="sam")
    with pytest.raises(ScrbenchError, match="quantile"):
        create_egfs(TINY, quantile=1.5)


def test_rounds_refill_the_buffer_from_the_refined_masks(egfs_run, fill_calls, tiny_scene):
    _, model, _ = egfs_run
    assert len(fill_calls) == 2
    assert fill_calls[0] is None                            # round 1: whole images
    masks = fill_calls[1]
    assert set(masks) == set(range(len(tiny_scene.mapping)))
    rounds = model.meta["rounds"]
    assert [r["masks_used"] for r in rounds] == [False, True]
    info = rounds[0]["mask"]
    kept = np.mean([m.mean() for m in masks.values()])
    assert kept == pytest.approx(info["kept_fraction"])
    assert 0 < kept < 0.75                                 # median refinement drops at least about half
    keep = info["label_keep"]
    assert {"expanded", "refined", "quantile-q0.5"} <= set(keep)
    assert keep["refined"]["all"] <= keep["expanded"]["all"]
    for key in ("error_maps_seconds", "expand_seconds", "refine_seconds"):
        assert info[key] >= 0
    # ceil(10 % of 8 x 6 cells) = 5 prompts, fewer where predictions are invalid
    assert 1 <= info["prompts_per_image"] <= 5
    # the masks' coverage, per image: the kept share of cells, before and after confidence refinement
    coverage = model.meta["mask_coverage"]
    assert [c["round"] for c in coverage] == [1] and coverage[0]["refined"]["images"] == len(tiny_scene.mapping)
    shares = [m[4::8, 4::8].mean() for m in masks.values()]
    assert coverage[0]["refined"]["mean"] == pytest.approx(np.mean(shares))
    assert coverage[0]["refined"]["std"] == pytest.approx(np.std(shares))
    assert 0 < coverage[0]["refined"]["mean"] <= coverage[0]["expanded"]["mean"] <= 1


def test_model_file_is_the_confidence_head(egfs_run):
    _, model, _ = egfs_run
    head = load_confidence_head(model.files[0])
    assert isinstance(head, ConfidenceHead) and head.width == 32
    assert model.size_bytes() < head.num_parameters() * 2 + 20_000


def test_localize_keeps_cells_above_the_median_confidence(egfs_run, tiny_scene, monkeypatch):
    method, model, _ = egfs_run
    seen = []
    original = PoseSolver.solve

    def spy(self, points2d, points3d, K, seed=0):
        seen.append(len(points2d))
        return original(self, points2d, points3d, K, seed)

    monkeypatch.setattr(PoseSolver, "solve", spy)
    estimates = method.localize(model, tiny_scene.queries)
    assert [e.frame_id for e in estimates] == [f.id for f in tiny_scene.queries]
    cells = 6 * 8
    assert all(0 < n <= cells // 2 for n in seen)


def test_pictures_are_written(egfs_run, tiny_scene, tmp_path):
    method, model, _ = egfs_run
    record = load_round_record(model.meta["picture_record"])
    assert len(record["rounds"]) == 1 and record["image"].shape == (48, 64, 3)
    step = record["rounds"][0]
    assert step["errors"].shape == (6, 8) and step["refined"].shape == (48, 64)
    png = plot_mask_rounds(record, tmp_path / "masks.png")
    image, conf = method.confidence_map(model, tiny_scene.queries[0])
    png2 = plot_confidence(image, conf, tmp_path / "conf.png")
    for p in (png, png2):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000


def test_quantile_and_ablation_variants_run(tiny_scene, tmp_path):
    torch.set_num_threads(2)
    for name in ("quantile-q0.3", "quantile-conf-q0.3"):
        q = create_method(name, TINY)
        model = q.map(tiny_scene, tmp_path / name, progress=False)
        info = model.meta["rounds"][0]["mask"]
        assert info["prompts_per_image"] == 0 and info["kept_fraction"] <= 0.3 + 1e-9
        assert type(q.load_model_head(model)) is (RegressionHead if name == "quantile-q0.3" else ConfidenceHead)
        # the label statistics hold the refined reading only where a confidence head refines
        assert ("quantile-conf-q0.5" in info.get("label_keep", {"quantile-conf-q0.5": 0})) == (name != "quantile-q0.3")
    plain = create_method("egfs-nomask-conf", TINY)
    model = plain.map(tiny_scene, tmp_path / "plain", progress=False)
    assert type(plain.load_model_head(model)) is ConfidenceHead
    assert "mask" not in model.meta["rounds"][0]
    assert len(plain.localize(model, tiny_scene.queries[:1])) == 1
    masks_only = create_method("egfs-mask-noconf", TINY)
    with pytest.raises(ScrbenchError, match="no confidence head"):
        masks_only.confidence_map(model, tiny_scene.queries[0])


ABLATION = {"egfs-nomask-noconf": (False, False), "egfs-mask-noconf": (True, False),
            "egfs-nomask-conf": (False, True), "egfs": (True, True)}


def test_the_four_ablation_rows_refresh_the_buffer_alike(tiny_scene, tmp_path, monkeypatch):
    """Table 4's rows differ in masks and confidence only: every one trains EGFS's epochs in its
    rounds and refills the buffer with fresh augmentations before each round (whole images where
    there are no masks), so the "masks" row no longer also toggles the refresh."""
    torch.set_num_threads(2)
    calls = []
    original = egfs_method.fill_buffer

    def recording(frames, backbone, profile, device, seed, masks=None, **kw):
        calls[-1].append((seed, masks is not None))
        return original(frames, backbone, profile, device, seed, masks=masks, **kw)

    monkeypatch.setattr(egfs_method, "fill_buffer", recording)
    fills = {}
    for name, (masks, confidence) in ABLATION.items():
        calls.append([])
        method = create_method(name, TINY)
        assert method.family == "egfs" and (method.config.masks, method.config.confidence) == (masks, confidence)
        model = method.map(tiny_scene, tmp_path / name, seed=3, progress=False)
        fills[name] = calls[-1]
        assert len(model.meta["rounds"]) == len(method.config.rounds()) == 2
        assert type(method.load_model_head(model)) is (ConfidenceHead if confidence else RegressionHead)
    seeds = {name: [seed for seed, _ in f] for name, f in fills.items()}
    assert all(s == seeds["egfs"] for s in seeds.values()) and len(set(seeds["egfs"])) == 2
    # round 1 samples whole images everywhere; round 2 from masks only where there are masks
    assert {name: [m for _, m in f] for name, f in fills.items()} == {
        name: [False, masks] for name, (masks, _) in ABLATION.items()}


def test_expander_options_round_trip():
    m = create_egfs(TINY, expander="points", expander_options={"radius": 2})
    assert m.config.expander_options == (("radius", 2),)
    assert m.expander().radius == 2
    with pytest.raises(ScrbenchError, match="unknown mask expander"):
        create_egfs(TINY, expander="nope").expander()


def test_sam_from_the_profile_maps_through_the_onnx_expander_and_hashes_its_files(tiny_scene, tmp_path,
                                                                                     monkeypatch):
    """``mask_expander = "sam-onnx"`` runs EGFS's rounds through tiny ONNX models; other model files give
    another hash, the same files under another path the same one."""
    from helpers.onnx_models import build_efficientvit_decoder, build_encoder

    encoder, decoder = build_encoder(tmp_path / "enc.onnx"), build_efficientvit_decoder(tmp_path / "dec.onnx")
    monkeypatch.setenv("SCRBENCH_SAM_ENCODER", str(encoder))
    monkeypatch.setenv("SCRBENCH_SAM_DECODER", str(decoder))
    torch.set_num_threads(2)
    sam = TINY.override(mask_expander="sam-onnx")
    method = create_method("egfs", sam)
    method.check()
    assert method.config.expander == "sam-onnx" and method.config.expander_fingerprint
    assert method.provenance()["expander"] == "sam-onnx" and "expander" in method.provenance()["overridden"]
    # how SAM combines the prompts is in the configuration (and its hash) and in the provenance
    assert dict(method.config.expander_options)["prompts"] == method.provenance()["expander_prompts"] == "joint"
    assert create_egfs(sam, expander_options={"prompts": "union"}).config_hash != method.config_hash
    model = method.map(tiny_scene, tmp_path / "model", progress=False)
    expander = method.expander()
    # one mask round (2 rounds of 1 epoch): at most one image embedding per mapping image
    assert 0 < expander.encoder_runs <= len(tiny_scene.mapping) and expander.decoder_runs > 0
    mask = model.meta["rounds"][0]["mask"]
    assert mask["prompts_per_image"] > 0 and 0 < mask["kept_fraction"] < 1
    assert len(method.localize(model, tiny_scene.queries[:1])) == 1
    same = create_method("egfs", sam).config_hash
    moved = tmp_path / "elsewhere.onnx"
    moved.write_bytes(decoder.read_bytes())
    monkeypatch.setenv("SCRBENCH_SAM_DECODER", str(moved))
    assert create_method("egfs", sam).config_hash == same
    other = build_efficientvit_decoder(tmp_path / "dec2.onnx", side=8)
    monkeypatch.setenv("SCRBENCH_SAM_DECODER", str(other))
    assert create_method("egfs", sam).config_hash != same == method.config_hash
