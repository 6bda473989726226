"""The command line as one consistent tool: outputs belong to their store, an ad-hoc run is its own
suite, one vocabulary (comma lists, scene specs, suite and table names), --version, --json on every
command that prints results, data on stdout and messages on stderr, progress without cursor codes,
help texts that state the real defaults, and `semantic` on a run's own model."""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path

import click
import pytest
from helpers.profiles import tiny_overrides_toml
from helpers.store import make_results, make_run
from helpers.toy import registered_toys

from scrbench import defaults
from scrbench.benchmark.cli import COMMANDS, LazyGroup, cli, main
from scrbench.benchmark.commands.options import split_values
from scrbench.benchmark.results.store import ResultStore
from scrbench.benchmark.scoring.metrics import summarize
from scrbench.version import __version__

TOYS = ("nearest-cli", "nearest-cli-b")


@pytest.fixture
def toys():
    with registered_toys(*TOYS, origin="test:cli") as names:
        yield names


@pytest.fixture(scope="module")
def data_root(tmp_path_factory) -> Path:
    """Two tiny generated scenes under a data root: ``synth/outdoor`` and ``synth/indoor``."""
    from scrbench.datasets.synthetic import SyntheticConfig, generate_scene

    root = tmp_path_factory.mktemp("data")
    cfg = SyntheticConfig(width=64, height=48, n_mapping=12, n_query=4)
    generate_scene("outdoor", root / "synth" / "outdoor", seed=1, config=cfg, progress=False)
    generate_scene("indoor", root / "synth" / "indoor", seed=2, config=cfg, progress=False)
    return root


def _suite(folder: Path, data_root: Path, methods=TOYS, name: str = "cli-check", extra: str = "") -> Path:
    path = folder / f"{name}.toml"
    scenes = [str(data_root / "synth" / "outdoor"), str(data_root / "synth" / "indoor")]
    path.write_text(f'name = "{name}"\nmethods = {json.dumps(list(methods))}\nscenes = {json.dumps(scenes)}\n'
                    f'profile = "cpu"\ntables = ["cambridge", "indoor6"]\n{extra}')
    return path


def _digests(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


# -- outputs belong to their store ------------------------------------------------------------------------


def test_a_run_with_another_store_leaves_the_first_stores_outputs_byte_identical(toys, data_root, tmp_path, capsys):
    suite = _suite(tmp_path, data_root)
    assert main(["run", "--suite", str(suite), "--store", str(tmp_path / "a.sqlite")]) == 0
    first = tmp_path / "a"  # beside the store, named after it
    assert (first / "report" / "index.html").is_file()
    assert sorted(p.name for p in (first / "tables" / "cli-check").iterdir()) == [
        "cambridge.csv", "cambridge.tex", "cambridge_wide.csv", "indoor6.csv", "indoor6.tex", "indoor6_wide.csv"]
    before = _digests(first)
    assert main(["run", "--suite", str(suite), "--store", str(tmp_path / "b.sqlite")]) == 0
    assert (tmp_path / "b" / "report" / "index.html").is_file()
    assert _digests(first) == before
    capsys.readouterr()


def test_overridden_methods_run_under_their_own_suite_name(toys, data_root, tmp_path, capsys):
    suite = _suite(tmp_path, data_root)
    store = tmp_path / "s.sqlite"
    args = ["run", "--suite", str(suite), "--store", str(store), "--no-report"]
    assert main([*args, "--methods", "nearest-cli-b"]) == 0
    err = capsys.readouterr().err
    with ResultStore(store) as db:
        (name,) = set(db.runs()["suite"])
    assert name.startswith("cli-check+custom-") and f"stored as suite {name!r}" in err
    assert main([*args, "--methods", "nearest-cli-b", "--json"]) == 0  # the same changes: the same name, cached
    rows = json.loads(capsys.readouterr().out)
    assert {r["suite"] for r in rows} == {name} and {r["status"] for r in rows} == {"cached"}
    assert main([*args, "--methods", "nearest-cli,nearest-cli-b"]) == 0  # the suite's own methods: its own name
    assert main([*args, "--scenes", str(data_root / "synth" / "indoor"), "--name", "indoor-only"]) == 0
    capsys.readouterr()
    with ResultStore(store) as db:
        runs = db.runs()
    assert set(runs["suite"]) == {name, "cli-check", "indoor-only"}
    assert set(runs.loc[runs["suite"] == name, "method"]) == {"nearest-cli-b"}
    assert set(runs.loc[runs["suite"] == "indoor-only", "scene"]) == {"synthetic_indoor_seed2_n12x4_64x48px"}
    assert main([*args, "--methods", "nearest-cli", "--name", "bad/name"]) == 2


def test_another_profile_drops_the_overrides_tuned_for_the_suites_own(toys, data_root, tmp_path, capsys):
    """Issue 37 item 7: a suite's [profile_overrides] belong to its profile; `--profile` drops them
    (keeping those the suite lists in overrides_for_every_profile), and the line before the run names
    every override it applies and each it dropped."""
    suite = _suite(tmp_path, data_root, methods=("nearest-cli",),
                   extra="[profile_overrides]\nepochs = 40\nrepro_tau_max = 100.0\n").read_text()
    suite = suite.replace('profile = "cpu"', 'profile = "quick"')
    plain = tmp_path / "plain.toml"
    plain.write_text(suite)
    store = tmp_path / "s.sqlite"
    assert main(["run", "--suite", str(plain), "--store", str(store), "--no-report", "--profile", "cpu"]) == 0
    err = capsys.readouterr().err
    assert ("profile cpu, overrides: none (dropped suite cli-check's overrides tuned for quick: epochs=40, "
            "repro_tau_max=100.0;") in err, err
    with ResultStore(store) as db:
        assert set(db.runs()["profile"]) == {"cpu"}  # the profile as it is, not cpu+custom
    kept = tmp_path / "kept.toml"
    kept.write_text(suite.replace("[profile_overrides]", 'overrides_for_every_profile = ["repro_tau_max"]\n'
                                                         "[profile_overrides]"))
    assert main(["run", "--suite", str(kept), "--store", str(store), "--no-report", "--profile", "cpu",
                 "--set", "batch_size=256"]) == 0
    err = capsys.readouterr().err
    assert ("profile cpu, overrides: batch_size=256, repro_tau_max=100.0 (dropped suite cli-check's overrides "
            "tuned for quick: epochs=40;") in err, err
    assert main(["run", "--suite", str(kept), "--store", str(store), "--no-report"]) == 0  # its own profile
    assert "profile quick, overrides: epochs=40, repro_tau_max=100.0\n" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text(suite.replace("[profile_overrides]", 'overrides_for_every_profile = ["seeds"]\n'
                                                        "[profile_overrides]"))
    assert main(["run", "--suite", str(bad), "--store", str(store), "--no-report"]) == 2
    assert "'overrides_for_every_profile' names seeds" in capsys.readouterr().err


def test_a_subset_reuses_the_stored_runs_of_its_parent_suite(toys, data_root, tmp_path, capsys):
    """Issue 37 item 8: `run --methods X` trains nothing the store holds already (same method,
    configuration hash, scene content, seed and code): each such run is recorded in the subset's suite
    as reused, naming the run it came from; the next run finds it cached."""
    suite = _suite(tmp_path, data_root)
    store = tmp_path / "s.sqlite"
    args = ["run", "--suite", str(suite), "--store", str(store), "--no-report", "--json"]
    assert main(args) == 0
    parent = {(r["method"], r["scene"]): r for r in json.loads(capsys.readouterr().out)}
    assert main([*args, "--methods", "nearest-cli"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["status"] for r in rows} == {"reused"} and len(rows) == 2, rows
    with ResultStore(store) as db:
        runs = db.runs(status="done").set_index("run_id")
    for row in rows:
        origin = parent[(row["method"], row["scene"])]
        assert row["suite"].startswith("cli-check+custom-") and row["run_id"] != origin["run_id"]
        assert row["note"].startswith(f"reused run {origin['run_id']} of suite 'cli-check'"), row
        copy, first = runs.loc[row["run_id"]], runs.loc[origin["run_id"]]
        assert copy["extra"]["reused_from"] == {"run_id": origin["run_id"], "suite": "cli-check"}
        assert copy["median_t_cm"] == first["median_t_cm"] and copy["mapping_s"] == first["mapping_s"]
        assert copy["config_hash"] == first["config_hash"] and copy["scene_fingerprint"] == first["scene_fingerprint"]
    with ResultStore(store) as db:
        assert len(db.queries(rows[0]["run_id"])) == len(db.queries(parent[(rows[0]["method"],
                                                                             rows[0]["scene"])]["run_id"]))
    assert main([*args, "--methods", "nearest-cli"]) == 0
    assert {r["status"] for r in json.loads(capsys.readouterr().out)} == {"cached"}


def test_a_run_writes_only_the_tables_its_methods_feed(toys, data_root, tmp_path, capsys):
    """Issue 37 item 8: `--name <the suite> --methods X` rewrites the tables X has a row in, not the
    suite's others."""
    from scrbench.benchmark.presentation.tables.rows import TABLE_ROWS, register_table_row

    register_table_row("prompts", "nearest-cli-b", "tau=10")  # a method of the prompts table only
    try:
        suite = _suite(tmp_path, data_root, extra="").read_text().replace(
            'tables = ["cambridge", "indoor6"]', 'tables = ["cambridge", "indoor6", "prompts"]')
        path = tmp_path / "three.toml"
        path.write_text(suite)
        store = tmp_path / "s.sqlite"
        assert main(["run", "--suite", str(path), "--store", str(store)]) == 0
        folder = tmp_path / "s" / "tables" / "cli-check"
        assert (folder / "prompts.csv").is_file() and (folder / "cambridge.csv").is_file()
        for table in folder.iterdir():
            table.unlink()
        capsys.readouterr()
        assert main(["run", "--suite", str(path), "--store", str(store), "--name", "cli-check",
                     "--methods", "nearest-cli"]) == 0
        assert sorted(p.name for p in folder.iterdir()) == [
            "cambridge.csv", "cambridge.tex", "cambridge_wide.csv", "indoor6.csv", "indoor6.tex", "indoor6_wide.csv"]
    finally:
        TABLE_ROWS["prompts"].unregister("nearest-cli-b")
    capsys.readouterr()


def test_tables_and_report_take_methods_and_scenes(toys, data_root, tmp_path, capsys):
    """Issue 37 item 8: `tables --methods/--scenes` and `report --methods/--scenes` show only those
    rows and scenes; an unknown name is one line naming what the store holds."""
    suite = _suite(tmp_path, data_root)
    store = tmp_path / "s.sqlite"
    assert main(["run", "--suite", str(suite), "--store", str(store), "--no-report"]) == 0
    capsys.readouterr()
    assert main(["tables", "--store", str(store), "--methods", "nearest-cli-b", "--json"]) == 0
    written = json.loads(capsys.readouterr().out)["suites"][0]["written"]
    long = next(Path(p) for p in written if p.endswith("cambridge.csv"))
    import pandas as pd

    measured = pd.read_csv(long).query("source == 'measured'")
    assert set(measured["method"]) == {"nearest-cli-b"}
    assert main(["tables", "--store", str(store), "--scenes", str(data_root / "synth" / "indoor"), "--json"]) == 0
    written = json.loads(capsys.readouterr().out)["suites"][0]["written"]
    assert not any(p.endswith("cambridge.csv") for p in written)  # the indoor scene stands in for Indoor6 only
    assert main(["tables", "--store", str(store), "--methods", "nosuch"]) == 2
    err = capsys.readouterr().err
    assert "no done run of method nosuch (the store holds: nearest-cli, nearest-cli-b)" in err
    html = tmp_path / "html"
    assert main(["report", "--store", str(store), "--html", str(html), "--methods", "nearest-cli"]) == 0
    capsys.readouterr()
    page = (html / "table-cambridge.html") if (html / "table-cambridge.html").is_file() else next(
        html.glob("*cambridge*.html"))
    text = page.read_text()
    assert "nearest-cli-b" not in text and "nearest-cli" in text


def test_the_summary_after_a_run_shows_each_tables_recall(toys, data_root, tmp_path, capsys):
    """Issue 37 item 6: the lines after a run show, per scene, the recall its tables show (the suite's
    indoor_recall for the indoor stand-in, 5cm/5deg elsewhere) and name the threshold."""
    suite = _suite(tmp_path, data_root, methods=("nearest-cli",), extra='indoor_recall = "50cm_5deg"\n')
    assert main(["run", "--suite", str(suite), "--store", str(tmp_path / "s.sqlite"), "--no-report"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "recall %" in lines[0] and "5cm5d" not in lines[0]
    indoor = next(line for line in lines if "synthetic_indoor" in line)
    outdoor = next(line for line in lines if "synthetic_outdoor" in line)
    assert "50cm/5deg" in indoor and "5cm/5deg" in outdoor and "50cm" not in outdoor


def test_tables_print_no_pandas_index_columns(toys, data_root, tmp_path, capsys):
    """Issue 37 item 10: the tables on stdout carry their block and scene headers, not `Unnamed: 0`."""
    suite = _suite(tmp_path, data_root)
    store = tmp_path / "s.sqlite"
    assert main(["run", "--suite", str(suite), "--store", str(store), "--no-report"]) == 0
    capsys.readouterr()
    assert main(["tables", "--store", str(store), "--table", "cambridge"]) == 0
    out = capsys.readouterr().out
    assert "Unnamed" not in out and "Cambridge Landmarks" in out and "Mapping Time" in out
    header = out.splitlines()[2]
    assert header.split()[:3] == ["Size", "Mapping", "Time"]
    assert any(line.startswith("Measured") and "nearest-cli" in line for line in out.splitlines())


def test_a_run_with_set_says_its_suite_name_and_the_gate_finds_it(toys, data_root, tmp_path, capsys):
    """Issue 37 item 10: `--set` stores the runs under another suite name and says so, with how to read
    them; `baseline check --store` names the renamed suite the store holds and reads it with
    `--stored-suite`."""
    suite = _suite(tmp_path, data_root, methods=("nearest-cli",))
    assert main(["run", "--suite", str(suite), "--store", str(tmp_path / "a.sqlite"), "--no-report",
                 "--set", "epochs=3"]) == 0
    err = capsys.readouterr().err
    name = re.search(r"runs are stored as suite '([^']+)'", err).group(1)
    assert name.startswith("cli-check+custom-") and "overrides epochs=3" in err
    assert f"--stored-suite {name}" in err
    store = tmp_path / "gate.sqlite"
    with ResultStore(store) as db:
        for method in ("ace", "egfs"):
            res = make_results(n=5)
            db.record(make_run(method=method, scene="synthetic_indoor_n40x40", suite="ci+custom-abc123"), res,
                      summarize(*res.errors(), res.seconds))
    assert main(["baseline", "check", "--store", str(store)]) == 2
    err = capsys.readouterr().err
    assert "no done runs of suite 'ci'; it holds ci+custom-abc123" in err and "--stored-suite ci+custom-abc123" in err
    status = main(["baseline", "check", "--store", str(store), "--stored-suite", "ci+custom-abc123"])
    out, err = capsys.readouterr()
    assert status in (0, 1) and "no done runs" not in err and "| ace | synthetic_indoor_n40x40 |" in out


def test_seeds_keep_the_suite_name(toys, data_root, tmp_path, capsys):
    suite = _suite(tmp_path, data_root, methods=("nearest-cli",))
    assert main(["run", "--suite", str(suite), "--store", str(tmp_path / "s.sqlite"), "--seeds", "2",
                 "--no-report", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["suite"] for r in rows} == {"cli-check"} and sorted({r["seed"] for r in rows}) == [0, 1]


# -- one vocabulary -----------------------------------------------------------------------------------------


def test_split_values_takes_repeated_flags_and_comma_lists():
    assert split_values(("egfs,egfs-sam", "ace", " egfs ,")) == ("egfs", "egfs-sam", "ace")
    assert split_values(None) == () and split_values("a,b") == ("a", "b")


def test_every_multi_value_option_takes_comma_lists():
    """No option of any command is a bare ``multiple=True``: each goes through the one helper (files
    excepted: a path may hold a comma)."""
    bare = []
    for name, command in _commands():
        for param in command.params:
            if (isinstance(param, click.Option) and param.multiple and param.callback is None
                    and not isinstance(param.type, click.Path)):
                bare.append(f"{name} {param.opts[0]}")
    assert bare == []


def test_comma_lists_reach_the_commands(toys, data_root, tmp_path, capsys):
    suite = _suite(tmp_path, data_root)
    assert main(["run", "--suite", str(suite), "--store", str(tmp_path / "s.sqlite"), "--no-report",
                 "--methods", "nearest-cli,nosuch"]) == 2
    err = capsys.readouterr().err
    assert "unknown method(s) nosuch;" in err and "nearest-cli,nosuch" not in err
    assert main(["run", "--suite", str(suite), "--store", str(tmp_path / "s.sqlite"), "--no-report",
                 "--methods", "nearest-cli", "--methods", "nearest-cli-b"]) == 0  # repeated: the suite's own
    capsys.readouterr()
    out = tmp_path / "t"
    assert main(["tables", "--store", str(tmp_path / "s.sqlite"), "--out", str(out),
                 "--table", "cambridge,indoor6", "--table", "prompts"]) == 0
    capsys.readouterr()
    assert sorted(p.name for p in (out / "tables" / "cli-check").glob("*.csv")) == [
        "cambridge.csv", "cambridge_wide.csv", "indoor6.csv", "indoor6_wide.csv"]  # prompts: no row of theirs
    assert main(["runs", "--store", str(tmp_path / "s.sqlite"), "--method", "nearest-cli,nearest-cli-b",
                 "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)) == 4


def test_scene_specs_map_to_the_names_the_store_shows(data_root, tmp_path, capsys):
    from scrbench.benchmark.execution.scenes import stored_scene_name

    assert stored_scene_name("synthetic:indoor") == "synthetic_indoor"
    assert stored_scene_name("synthetic:indoor:3") == "synthetic_indoor_seed3"
    assert stored_scene_name(str(data_root / "synth" / "outdoor")) == "synthetic_outdoor_seed1_n12x4_64x48px"
    assert stored_scene_name("synth/indoor", data_root) == "synthetic_indoor_seed2_n12x4_64x48px"
    assert stored_scene_name("KingsCollege") == "KingsCollege"
    store = tmp_path / "s.sqlite"
    with ResultStore(store) as db:
        for scene in ("synthetic_indoor", "synthetic_indoor_seed2_n12x4_64x48px", "KingsCollege"):
            res = make_results(n=5)
            db.record(make_run(scene=scene), res, summarize(*res.errors(), res.seconds))
    for spec, expected in (("synthetic:indoor", ["synthetic_indoor"]),
                           ("synth/indoor", ["synthetic_indoor_seed2_n12x4_64x48px"]),
                           (str(data_root / "synth" / "indoor"), ["synthetic_indoor_seed2_n12x4_64x48px"]),
                           ("KingsCollege,synthetic:indoor", ["synthetic_indoor", "KingsCollege"])):
        assert main(["runs", "--store", str(store), "--scene", spec, "--data-root", str(data_root), "--json"]) == 0
        assert sorted(r["scene"] for r in json.loads(capsys.readouterr().out)) == sorted(expected), spec
    # check and score read a scene named under the data root, as run does
    assert main(["check", "synth/indoor", "--data-root", str(data_root), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ok"] is True
    poses = tmp_path / "poses.txt"
    from scrbench.datasets.loader import load_scene

    scene = load_scene(data_root / "synth" / "indoor")
    lines = []
    for f in scene.queries:
        from scipy.spatial.transform import Rotation

        w2c = f.world_to_cam
        qx, qy, qz, qw = Rotation.from_matrix(w2c[:3, :3]).as_quat()
        lines.append(f"{f.id} {qw} {qx} {qy} {qz} {w2c[0, 3]} {w2c[1, 3]} {w2c[2, 3]}")
    poses.write_text("\n".join(lines) + "\n")
    assert main(["score", "--scene", "synth/indoor", "--data-root", str(data_root), "--poses", str(poses),
                 "--store", str(store), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scene"] == "synthetic_indoor_seed2_n12x4_64x48px" and out["median_t_cm"] == pytest.approx(0.0, abs=1e-6)


def test_a_generated_scene_is_named_after_its_content(tmp_path, capsys):
    """Issue 37 item 5: another frame count (a spec's options, `synth --frames`) is another scene
    and gets another name; the demo's default scenes keep theirs; many other changes a fingerprint."""
    from scrbench.benchmark.execution.scenes import stored_scene_name
    from scrbench.datasets.synthetic import SyntheticConfig, synthetic_scene_name

    assert stored_scene_name("synthetic:indoor:0:n_mapping=24,n_query=12") == "synthetic_indoor_n24x12"
    assert stored_scene_name("synthetic:indoor:0:n_mapping=24") == "synthetic_indoor_n24x20"
    assert stored_scene_name("synthetic:outdoor:3:width=160,height=120") == "synthetic_outdoor_seed3_160x120px"
    assert synthetic_scene_name("indoor", 0, SyntheticConfig()) == "synthetic_indoor"
    other = synthetic_scene_name("indoor", 0, SyntheticConfig(n_posters=3))
    assert re.fullmatch(r"synthetic_indoor_c[0-9a-f]{8}", other)
    assert other != synthetic_scene_name("indoor", 0, SyntheticConfig(n_posters=4))
    assert main(["synth", "indoor", str(tmp_path / "room"), "--frames", "3", "2", "--width", "32", "--height",
                 "24", "--json", "--quiet"]) == 0
    made = json.loads(capsys.readouterr().out)
    assert made["name"] == "synthetic_indoor_n3x2_32x24px"
    from scrbench.datasets.ace_layout import read_scene_metadata

    assert read_scene_metadata(tmp_path / "room")["name"] == made["name"]


@pytest.mark.slow
def test_check_generates_a_synthetic_spec(tmp_path, capsys):
    assert main(["check", "synthetic:indoor", "--store", str(tmp_path / "s.sqlite"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ok"] is True
    assert (tmp_path / "s" / "scenes" / "synthetic-indoor-seed0" / "scene.json").is_file()


def test_suite_and_table_names_agree(tmp_path, capsys):
    from scrbench.benchmark.presentation.tables import TABLES
    from scrbench.benchmark.presentation.tables.reference import get_spec
    from scrbench.benchmark.suites import builtin_suites, load_suite

    assert load_suite("error-mask").name == load_suite("error_mask").name == "error_mask"
    assert get_spec("error-mask").name == "error_mask"
    # every built-in suite feeding one table is named as the table
    for name in builtin_suites():
        suite = load_suite(name)
        if len(suite.tables) == 1 and suite.tables[0] in TABLES:
            assert suite.name == suite.tables[0], name
    store = tmp_path / "s.sqlite"
    with ResultStore(store) as db:
        for suite in ("error-mask", "error_mask"):  # a store written before the rename, and after
            res = make_results(n=5)
            db.record(make_run(suite=suite, config_hash=suite), res, summarize(*res.errors(), res.seconds))
    assert main(["runs", "--store", str(store), "--suite", "error-mask", "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)) == 2


def test_version_is_the_packages_and_runs_record_it(toys, data_root, tmp_path, capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"scrbench {__version__}"
    suite = _suite(tmp_path, data_root, methods=("nearest-cli",))
    assert main(["run", "--suite", str(suite), "--store", str(tmp_path / "s.sqlite"), "--no-report"]) == 0
    with ResultStore(tmp_path / "s.sqlite") as db:
        assert set(db.runs()["code_version"]) == {__version__}


# -- output streams ----------------------------------------------------------------------------------------


def _commands():
    """(name, click command) of every command and subcommand."""
    ctx = click.Context(cli)
    for name in COMMANDS:
        command = LazyGroup.get_command(cli, ctx, name)
        if isinstance(command, click.Group):
            for sub, subcommand in command.commands.items():
                yield f"{name} {sub}", subcommand
        else:
            yield name, command


#: Commands that print results; each has --json (the others only act: download, demo's run is run).
RESULT_COMMANDS = {"bench", "check", "compare", "export", "methods", "prepare cambridge", "prepare indoor6",
                   "prepare 7scenes", "prepare 12scenes", "prepare colmap", "report", "run", "demo", "runs",
                   "score", "semantic", "suites", "synth", "tables", "gpu-check"}


def test_every_command_that_prints_results_has_json():
    names = dict(_commands())
    assert set(names) >= RESULT_COMMANDS
    for name in RESULT_COMMANDS:
        assert "--json" in {o for p in names[name].params for o in getattr(p, "opts", [])}, name


def test_json_documents_and_message_streams(toys, data_root, tmp_path, capsys):
    store = tmp_path / "s.sqlite"
    suite = _suite(tmp_path, data_root)
    assert main(["run", "--suite", str(suite), "--store", str(store)]) == 0
    captured = capsys.readouterr()
    assert captured.out.splitlines()[0].split()[:3] == ["method", "scene", "seed"]  # the job table: data
    assert "wrote " in captured.err and "wrote " not in captured.out  # written files: messages
    cases = {
        "methods": ["methods", "--json"],
        "suites": ["suites", "--json"],
        "runs": ["runs", "--store", str(store), "--json"],
        "tables": ["tables", "--store", str(store), "--json"],
        "report": ["report", "cli-check", "--store", str(store), "--json"],
        "synth": ["synth", "indoor", str(tmp_path / "syn"), "--frames", "2", "1", "--width", "32", "--height",
                  "24", "--json"],
        "export": ["export", str(tmp_path / "q.csv"), "--store", str(store), "--json"],
        "check": ["check", "synth/outdoor", "--data-root", str(data_root), "--json"],
    }
    for name, argv in cases.items():
        assert main(argv) == 0, name
        captured = capsys.readouterr()
        json.loads(captured.out)  # exactly one JSON document on stdout
        assert "wrote " not in captured.out, name
    for name, argv in (("synth", [*cases["synth"][:-1]]), ("export", cases["export"][:-1])):
        assert main(argv) == 0, name
        assert capsys.readouterr().out == "", f"{name} printed messages on stdout"
    assert main(cases["tables"][:-1]) == 0  # the tables are its result: on stdout, the files written on stderr
    captured = capsys.readouterr()
    assert captured.out.startswith("== ") and "wrote " not in captured.out and "wrote " in captured.err


def test_progress_is_plain_lines_off_a_terminal_and_quiet_silences_it(tmp_path, monkeypatch):
    import io

    from scrbench.progress import PlainProgress, progress_bar, set_quiet

    monkeypatch.setenv(defaults.PROGRESS_SECONDS_ENV, "0")
    stream = io.StringIO()  # not a terminal
    bar = progress_bar(range(3), desc="masks", unit="img", file=stream)
    assert isinstance(bar, PlainProgress)
    assert list(bar) == [0, 1, 2]
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("masks: 1/3 img (33%)") and lines[-1].startswith("masks: 3/3 img (100%)")
    assert "\r" not in stream.getvalue() and "\x1b" not in stream.getvalue()
    monkeypatch.setenv(defaults.PROGRESS_SECONDS_ENV, "3600")  # nothing within the interval: silent
    quiet = io.StringIO()
    with progress_bar(total=10, desc="buffer", file=quiet) as b:
        b.update(10)
    assert quiet.getvalue() == ""
    monkeypatch.setenv(defaults.PROGRESS_SECONDS_ENV, "0")
    set_quiet(True)
    try:
        silenced = io.StringIO()
        list(progress_bar(range(3), desc="x", file=silenced))
        assert silenced.getvalue() == ""
    finally:
        set_quiet(False)


ACE_TINY = tiny_overrides_toml(buffer_size=4000, samples_per_image=400, batch_size=1000)


@pytest.fixture(scope="module")
def ace_run(data_root, tmp_path_factory):
    """One real tiny ACE run on the indoor scene (its model and labels on disk), in its store; its
    stderr as a log file would hold it (not a terminal, a progress line at every update)."""
    import contextlib
    import io
    import os

    folder = tmp_path_factory.mktemp("ace")
    suite = folder / "ace.toml"
    suite.write_text(f'name = "ace-tiny"\nmethods = ["ace"]\nscenes = ["{data_root / "synth" / "indoor"}"]\n'
                     f'profile = "cpu"\n{ACE_TINY}')
    store = folder / "s.sqlite"
    log = io.StringIO()
    old = os.environ.get(defaults.PROGRESS_SECONDS_ENV)
    os.environ[defaults.PROGRESS_SECONDS_ENV] = "0"
    try:
        with contextlib.redirect_stderr(log):
            assert main(["run", "--suite", str(suite), "--store", str(store), "--device", "cpu", "--no-report"]) == 0
    finally:
        if old is None:
            os.environ.pop(defaults.PROGRESS_SECONDS_ENV)
        else:
            os.environ[defaults.PROGRESS_SECONDS_ENV] = old
    return store, suite, log.getvalue()


def test_a_real_run_shows_progress_as_plain_lines(ace_run):
    err = ace_run[2]
    assert "buffer: " in err and "train: " in err and "suite ace-tiny: 1/1 job (100%)" in err
    assert "\r" not in err and "\x1b" not in err


def test_quiet_silences_progress_per_command_and_globally(toys, data_root, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv(defaults.PROGRESS_SECONDS_ENV, "0")
    suite = _suite(tmp_path, data_root)

    def args(store: str) -> list[str]:
        return ["run", "--suite", str(suite), "--store", str(tmp_path / store), "--no-report"]

    assert main(args("p.sqlite")) == 0
    assert "suite cli-check: 4/4 job (100%)" in capsys.readouterr().err
    assert main([*args("q.sqlite"), "--quiet"]) == 0
    assert "suite cli-check" not in capsys.readouterr().err
    assert main(["--quiet", *args("r.sqlite")]) == 0
    assert "suite cli-check" not in capsys.readouterr().err
    assert not os.environ.get(defaults.QUIET_ENV)  # --quiet holds for that command only


def test_semantic_uses_and_stores_the_runs_own_model(ace_run, data_root, capsys):
    store = ace_run[0]
    out = store.parent / store.stem
    models = sorted(p for p in out.glob("models/*/*/*/seed*") if p.is_dir())
    assert len(models) == 1
    spec = str(data_root / "synth" / "indoor")
    assert main(["semantic", "--method", "ace", "--scene", spec, "--store", str(store), "--device", "cpu",
                 "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    with ResultStore(store) as db:
        run = db.latest_runs(method="ace").iloc[0]
    assert payload["run_id"] == int(run["run_id"]) and Path(payload["model"]) == models[0]
    assert {r["label"] for r in payload["labels"]} >= {"textured"} and all(r["cells"] > 0 for r in payload["labels"])
    assert (models[0] / "semantic.csv").is_file() and (models[0] / "semantic.png").is_file()
    assert sorted(p for p in out.glob("models/*/*/*/seed*") if p.is_dir()) == models  # nothing trained anew
    # printed as a table on stdout, what it wrote on stderr
    assert main(["semantic", "--run", str(int(run["run_id"])), "--store", str(store), "--device", "cpu"]) == 0
    captured = capsys.readouterr()
    assert "median_reprojection_px" in captured.out and "wrote " in captured.err
    head = models[0] / "head.pt"
    saved = head.read_bytes()
    head.unlink()
    try:
        assert main(["semantic", "--method", "ace", "--scene", spec, "--store", str(store)]) == 2
        assert "no head.pt" in capsys.readouterr().err
    finally:
        head.write_bytes(saved)
    assert main(["semantic", "--method", "egfs", "--scene", spec, "--store", str(store)]) == 2
    assert "no stored run of egfs" in capsys.readouterr().err


# -- help texts ----------------------------------------------------------------------------------------------


def test_help_states_the_real_defaults():
    """Every option with a default says it (click's [default: ...] or the help text's own "default"),
    and every store option names the real store file."""
    missing = []
    for name, command in _commands():
        for p in command.params:
            unset = p.default is None or type(p.default).__name__ == "Sentinel"  # click's "no default"
            if not isinstance(p, click.Option) or p.is_flag or p.multiple or unset or p.default in ((), False):
                continue
            if not (p.show_default or "default" in (p.help or "").lower()):
                missing.append(f"{name} {p.opts[0]}")
    assert missing == []
    stores = [(name, p.help or "") for name, command in _commands() for p in command.params
              if isinstance(p, click.Option) and p.opts[0] == "--store"]
    assert len(stores) >= 10
    for name, text in stores:
        if "default" in text:
            assert defaults.store_help() in text and ".db" not in text, name


# -- the small things a new user met (issue 26, item 8) ---------------------------------------------------------


def test_a_synthetic_scenes_options_are_not_split_at_their_commas():
    spec = "synthetic:outdoor:0:n_mapping=24,n_query=12"
    assert split_values((spec,)) == (spec,)
    assert split_values((f"{spec},synthetic:indoor", "ace")) == (spec, "synthetic:indoor", "ace")
    assert split_values(("synthetic:indoor:1:n_query=8,n_mapping=16,width=64",)) == (
        "synthetic:indoor:1:n_query=8,n_mapping=16,width=64",)
    assert split_values(("a,n_query=1",)) == ("a", "n_query=1")  # no options before it: a value of its own
    # profile fields for --set: each FIELD=VALUE its own value (the scene rule glued them into one)
    assert split_values(("repro_tau_max=100.0,max_repro_error=2000.0",)) == (
        "repro_tau_max=100.0", "max_repro_error=2000.0")
    assert split_values(("egfs.tau=0.2,synthetic:indoor:0:n_query=8,width=64",)) == (
        "egfs.tau=0.2", "synthetic:indoor:0:n_query=8,width=64")


def test_run_accepts_a_synthetic_scene_with_two_options(toys, tmp_path, capsys):
    assert main(["run", "--methods", "nearest-cli", "--scenes",
                 "synthetic:outdoor:0:n_mapping=4,n_query=2,width=64,height=48", "--store",
                 str(tmp_path / "s.sqlite"), "--out", str(tmp_path / "o"), "--no-report", "--json", "-q"]) == 0
    captured = capsys.readouterr()
    assert [r["status"] for r in json.loads(captured.out)] == ["done"]
    # the run ends with its wall time, the load it met and the machine's calibration
    last = captured.err.strip().splitlines()[-1]
    assert re.fullmatch(r"run: \d+ s; load average [\d.]+ at the start, [\d.]+ at the end; "
                        r"calibration \d+ GFLOP/s \(single-thread fp32 matmul\)", last), last
    with ResultStore(tmp_path / "s.sqlite") as db:  # and every run records the machine's state in its extra
        machine = db.runs().iloc[0]["extra"]["machine"]
    assert machine["calibration_gflops"] > 0 and {"load_average", "load_average_end"} <= set(machine)


def test_every_command_takes_quiet_after_its_name(tmp_path, capsys):
    for name in COMMANDS:
        command = LazyGroup.get_command(cli, click.Context(cli), name)
        assert any(p.name == "quiet" and "-q" in p.opts for p in command.params), name
    assert main(["score", "-q", "--help"]) == 0 and "--quiet" in capsys.readouterr().out


def test_runs_shows_a_blank_error_for_a_done_run(tmp_path, capsys):
    store = tmp_path / "s.sqlite"
    res = make_results()
    with ResultStore(store) as db:
        db.record(make_run(), res, summarize(*res.errors(), res.seconds))
        db.record(make_run(method="egfs", status="failed", error="RuntimeError: boom"), None, None)
    assert main(["runs", "--store", str(store)]) == 0
    out = capsys.readouterr().out
    assert "RuntimeError: boom" in out and "None" not in out


def test_the_public_api_is_listed_by_dir():
    import scrbench

    listed = dir(scrbench)
    assert {"Method", "create_method", "register_method", "Estimate", "Model", "available_methods"} <= set(listed)


def test_pytest_prints_skip_reasons():
    import tomllib

    config = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    assert "-rs" in config["tool"]["pytest"]["ini_options"]["addopts"].split()


def test_a_suites_indoor_recall_is_recorded_with_its_runs(toys, tmp_path, capsys):
    suite = tmp_path / "room.toml"
    suite.write_text('name = "room"\nprofile = "quick"\nmethods = ["nearest-cli"]\nindoor_recall = "50cm_5deg"\n'
                     'scenes = ["synthetic:indoor:0:n_mapping=4,n_query=2,width=64,height=48"]\n')
    assert main(["run", "--suite", str(suite), "--store", str(tmp_path / "s.sqlite"), "--out", str(tmp_path / "o"),
                 "--no-report", "-q"]) == 0
    with ResultStore(tmp_path / "s.sqlite") as db:
        assert db.runs().iloc[0]["extra"]["indoor_recall"] == "50cm_5deg"
