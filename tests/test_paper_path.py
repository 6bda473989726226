"""The paper path: the profile names the pose solver, the backbone and the mask expander; ``paper`` runs
what the paper ran or stops while planning (one line naming the variable), unless the user overrides
explicitly; every run stores what ran (its provenance) and the report reads it."""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers.methods import planar_scene, write_scene
from helpers.profiles import TINY, TINY_FIELDS

from scrbench.benchmark.cli import main
from scrbench.benchmark.execution.runner import plan_jobs, run_job
from scrbench.benchmark.presentation.tables.rows import TABLE_ROWS
from scrbench.benchmark.results.provenance import paper_differences, run_provenance
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.suites import Suite
from scrbench.errors import ScrbenchError
from scrbench.methods.common.scr_method import solver_options
from scrbench.methods.profiles import PROFILES, get_profile
from scrbench.methods.registry import available_methods, create_method

ENV = ("SCRBENCH_ACE_ENCODER", "SCRBENCH_SAM_ENCODER", "SCRBENCH_SAM_DECODER")
#: Toy sizes on top of ``paper`` (its backbone, expander and solver stay the paper's).
TOY = dict(TINY_FIELDS)


@pytest.fixture(autouse=True)
def no_model_files(monkeypatch):
    for name in ENV:
        monkeypatch.delenv(name, raising=False)


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory) -> Path:
    scene = planar_scene(tmp_path_factory.mktemp("frames"), n_mapping=6, n_queries=2, size=(48, 64))
    return write_scene(scene, tmp_path_factory.mktemp("wall") / "wall")


def _suite(methods, scene: Path, profile: str = "paper", **overrides) -> Suite:
    return Suite(name="paper-path", methods=tuple(methods), scenes=(str(scene),), profile=profile,
                 profile_overrides={**TOY, **overrides})


# -- the profiles ------------------------------------------------------------------------------------
def test_paper_names_what_the_paper_ran_and_the_cpu_profiles_what_runs_anywhere():
    paper = PROFILES["paper"]
    assert (paper.backbone, paper.mask_expander, paper.pose_solver, paper.fill_batch) == ("ace", "sam-onnx",
                                                                                         "dsac", 1)
    assert (paper.ransac_hypotheses, paper.inlier_threshold_px) == (64, 10.0)
    for name in ("cpu", "quick"):
        p = PROFILES[name]
        assert (p.backbone, p.mask_expander, p.fill_batch) == ("auto", "segments", 4)
        assert p.pose_solver == PROFILES["cpu"].pose_solver != ""


def test_an_override_is_remembered_and_a_replace_is_not():
    custom = get_profile("paper").override(backbone="xfeat", epochs=3)
    assert custom.name == "paper+custom" and custom.base_name == "paper"
    assert custom.overrides == ("backbone", "epochs") and custom.overridden("backbone")
    assert not custom.overridden("mask_expander")
    assert custom.override(mask_expander="segments").overrides == ("backbone", "epochs", "mask_expander")
    assert custom.override(mask_expander="segments").name == "paper+custom"
    assert get_profile("paper").replace(backbone="xfeat").overrides == ()
    # the record of overrides is not a hyperparameter: two profiles with equal values hash alike
    plain = get_profile("paper").replace(backbone="xfeat", epochs=3)
    assert custom.identity(("ace", "egfs")) == plain.identity(("ace", "egfs")) and custom.backbone == plain.backbone


def test_the_profile_names_the_solver_and_its_parameters():
    method = create_method("ace", TINY.replace(pose_solver="pycolmap"))
    assert method.config.pose_backend == "pycolmap" and method.pose_solver().backend == "pycolmap"
    assert create_method("ace", TINY.replace(pose_solver="opencv")).config_hash != method.config_hash
    paper = get_profile("paper").replace(ransac_hypotheses=32, ransac_max_tries=5000)
    options = solver_options("dsac", paper)
    assert options == {"hypotheses": 32, "inlier_alpha": 100.0, "beta_factor": 5.0, "max_reprojection_px": 100.0,
                       "max_refinement_steps": 100, "max_tries": 5000}
    assert solver_options("opencv", paper) == {}
    with pytest.raises(ScrbenchError, match="unknown pose solver backend 'nope'"):
        create_method("ace", TINY.replace(pose_solver="nope")).check()


def test_dsac_gets_the_ransac_parameters_from_the_profile():
    """``ransac_hypotheses`` is read: the dsac solver a method builds carries the profile's values."""
    solver = create_method("ace", TINY.replace(pose_solver="dsac", ransac_hypotheses=24)).pose_solver()
    # the threshold in the profile's pixels: its value at 480 px times image_height / 480
    assert solver.backend == "dsac" and solver.threshold_px == TINY.inlier_threshold_px * TINY.image_height / 480
    assert solver.options["hypotheses"] == 24 and solver.options["max_tries"] == TINY.ransac_max_tries


# -- no silent substitutes -----------------------------------------------------------------------------
def test_paper_without_the_ace_encoder_stops_while_planning(scene_dir, tmp_path):
    suite = _suite(["ace"], scene_dir, mask_expander="segments")
    with pytest.raises(ScrbenchError, match="SCRBENCH_ACE_ENCODER") as info:
        plan_jobs(suite, tmp_path / "db.sqlite", tmp_path / "out")
    assert "\n" not in str(info.value) and "--backbone xfeat" in str(info.value)
    assert not (tmp_path / "out" / "scenes").exists()  # before any scene is resolved
    assert len(plan_jobs(_suite(["ace"], scene_dir, backbone="xfeat"), tmp_path / "db.sqlite", tmp_path / "out")) == 1


@pytest.mark.parametrize("method", ["egfs", "egfs-dual", "egfs-tau5", "egfs-mask-noconf"])
def test_paper_without_sam_files_stops_while_planning(method, scene_dir, tmp_path):
    suite = _suite([method], scene_dir, backbone="xfeat")
    with pytest.raises(ScrbenchError) as info:
        plan_jobs(suite, tmp_path / "db.sqlite", tmp_path / "out")
    text = str(info.value)
    assert "\n" not in text and "SCRBENCH_SAM_ENCODER" in text and "SCRBENCH_SAM_DECODER" in text
    assert "--expander segments" in text


@pytest.mark.parametrize("method", ["quantile-q0.5", "quantile-conf-q0.5", "egfs-nomask-conf",
                                    "egfs-nomask-noconf", "ace", "ace-quad"])
def test_methods_that_expand_nothing_need_no_sam_files(method, scene_dir, tmp_path):
    assert plan_jobs(_suite([method], scene_dir, backbone="xfeat"), tmp_path / "db.sqlite", tmp_path / "out")


def test_the_command_line_says_one_line_and_stores_nothing(scene_dir, tmp_path, capsys):
    store = tmp_path / "db.sqlite"
    suite = tmp_path / "suite.toml"
    overrides = "\n".join(f"{k} = {str(v).lower() if isinstance(v, bool) else v}" for k, v in TOY.items())
    suite.write_text(f'name = "p"\nmethods = ["egfs"]\nscenes = ["{scene_dir}"]\nprofile = "paper"\n'
                     f"[profile_overrides]\n{overrides}\n")
    base = ["run", "--suite", str(suite), "--store", str(store), "--out", str(tmp_path / "out"), "--no-report"]
    assert main(base) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "SCRBENCH_ACE_ENCODER" in err[0]
    assert main([*base, "--backbone", "xfeat"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "SCRBENCH_SAM_ENCODER and SCRBENCH_SAM_DECODER" in err[0]
    assert not store.exists()


# -- provenance -----------------------------------------------------------------------------------------
def _stored_provenance(store: Path) -> dict[str, dict]:
    with ResultStore(store) as db:
        runs = db.runs()
    return {r.method: {**r.config["provenance"], "stored_profile": r.profile} for r in runs.itertuples()}


def test_every_run_stores_what_ran(scene_dir, tmp_path):
    """With explicit overrides ``paper`` runs, and each run's configuration says what ran and what the
    user chose (the expander and backbone overridden, the solver the profile's)."""
    suite = _suite(["ace", "egfs", "quantile-q0.5"], scene_dir, backbone="xfeat", mask_expander="segments",
                   buffer_size=400, batch_size=200)
    jobs = plan_jobs(suite, tmp_path / "db.sqlite", tmp_path / "out", device="cpu")
    rows = [run_job(job) for job in jobs]
    assert all(r.status == "done" for r in rows), [r.error for r in rows]
    stored = _stored_provenance(tmp_path / "db.sqlite")
    for method in ("ace", "egfs", "quantile-q0.5"):
        p = stored[method]
        assert p["profile"] == "paper" and p["stored_profile"] == "paper+custom"
        assert p["backbone"] == "xfeat" and "backbone" in p["overridden"]
        assert p["pose_solver"] == "dsac" and "pose_solver" not in p["overridden"]
        assert "mask_expander" in p["profile_overrides"]
    assert stored["egfs"]["expander"] == "segments" and "expander" in stored["egfs"]["overridden"]
    for method in ("ace", "quantile-q0.5"):  # they expand nothing
        assert stored[method]["expander"] is None and "expander" not in stored[method]["overridden"]


def test_an_ensemble_states_its_members_provenance():
    quad = create_method("ace-quad", TINY.override(pose_solver="opencv"))
    assert quad.provenance() == quad.member.provenance()
    assert "pose_solver" in quad.provenance()["overridden"]


def test_the_tables_and_report_read_the_stored_provenance():
    """What the runner stores under ``config["provenance"]`` is what the tables and the report print,
    over what the configuration itself says."""
    run = {"family": "egfs", "backbone": "xfeat", "profile": "paper", "device": "cpu",
           "config": {"config": {"expander": "segments", "pose_backend": "opencv"},
                      "provenance": {"profile": "paper", "backbone": "xfeat", "expander": "sam-onnx",
                                     "pose_solver": "dsac", "overridden": ["backbone"]}}}
    got = run_provenance(run)
    assert (got["expander"], got["pose_solver"], got["overridden"]) == ("sam-onnx", "dsac", ("backbone",))
    assert paper_differences(got) == {"backbone": "xfeat"}
    run["config"]["provenance"]["expander"] = None  # recorded: no expander ran
    assert run_provenance(run)["expander"] == "-"


# -- names --------------------------------------------------------------------------------------------
def test_every_table_row_is_a_registered_method():
    known = set(available_methods())
    for table, rows in TABLE_ROWS.items():
        missing = [m for m in rows.names() if m not in known]
        assert not missing, (table, missing)


@pytest.mark.parametrize("backend", ["opencv", "pycolmap", "dsac"])
def test_every_backend_takes_every_derived_seed(backend):
    """Localization seeds are 32-bit (``derive_seed``): one past a C int must still give a pose."""
    import numpy as np
    from helpers.correspondences import grid_query

    from scrbench.methods.common.pose_solver import PoseSolver

    q = grid_query(np.random.default_rng(0), 0.5, cols=40, rows=30)
    solver = PoseSolver(backend, 10.0)
    for seed in (0, 2**31 - 1, 2**31, 2**32 - 1):
        est = solver.solve(q.pixels, q.world, q.K, seed=seed)
        assert not est.failed and np.linalg.norm(est.cam_to_world[:3, 3] - q.cam_to_world[:3, 3]) < 0.05, seed
