"""Bad-input corpus at the command line, beyond the dataset corpus of
``tests/test_bad_input_datasets.py`` (damaged scenes under ``scrbench check``): unknown method and
suite names, malformed suite files, bad poses files for ``scrbench score``, and results stores that
are not databases or are newer than this scrbench, under every command that opens one (run,
runs, tables, score, report, compare).

Every case is generated here and must give: a non-zero exit status, exactly one line on stderr that
names the file (or the unknown name) and the problem, no traceback (``--debug`` raises it instead),
and a results store that is byte-for-byte what it was (and no store created where there was none).

ONNX files reach the command line through the ``sam-onnx`` expander (``--expander sam-onnx``, files
from SCRBENCH_SAM_ENCODER / _DECODER): a wrong signature, a file that is not ONNX, a missing file or
unset variables stop ``scrbench run`` while it plans, before anything is stored.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import shutil
import sqlite3
import subprocess
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from helpers.cli import run_cli
from helpers.raw import write_ace_scene

from scrbench.benchmark.cli import main
from scrbench.errors import ScrbenchError

REPO = Path(__file__).resolve().parents[1]
GOOD_POSES = "test-000 1 0 0 0 0.1 0.2 0.3\ntest-001 1 0 0 0 0 0 1\n"


@dataclass
class Ctx:
    """What a case builds its command from."""

    tmp: Path
    scene: Path
    store: Path
    good: Path  # a sound store holding one run (a copy, for the commands that take two)
    env: pytest.MonkeyPatch

    @property
    def twin(self) -> Path:
        """A second scene whose scene.json carries the first's name."""
        from scrbench.datasets.ace_layout import read_scene_metadata

        return self.named_scene(read_scene_metadata(self.scene)["name"], "twin")

    def named_scene(self, name: str, folder: str = "named") -> Path:
        """A copy of the scene whose scene.json says ``name``."""
        root = self.tmp / folder
        if not root.exists():
            shutil.copytree(self.scene, root)
        (root / "scene.json").write_text(json.dumps({"name": name}))
        return root

    def sam(self, encoder: Path | None, decoder: Path | None) -> list[str]:
        """``scrbench run --expander sam-onnx`` of ``egfs`` with the SAM variables set (None: unset)."""
        for name, path in (("SCRBENCH_SAM_ENCODER", encoder), ("SCRBENCH_SAM_DECODER", decoder)):
            if path is None:
                self.env.delenv(name, raising=False)
            else:
                self.env.setenv(name, str(path))
        return self.run(self.suite(_good_suite(self, methods='["egfs"]')), "--expander", "sam-onnx")

    def suite(self, text: str | bytes, name: str = "suite.toml") -> Path:
        path = self.tmp / name
        path.write_bytes(text if isinstance(text, bytes) else text.encode())
        return path

    def poses(self, text: str | bytes, name: str = "poses.txt") -> Path:
        path = self.tmp / name
        path.write_bytes(text if isinstance(text, bytes) else text.encode())
        return path

    def run(self, suite: str | Path, *extra: str) -> list[str]:
        return ["run", "--suite", str(suite), "--store", str(self.store), "--out", str(self.tmp / "out"),
                "--no-report", *extra]

    def score(self, poses: Path, *extra: str) -> list[str]:
        return ["score", "--scene", str(self.scene), "--poses", str(poses), "--store", str(self.store), *extra]


def _good_suite(ctx: Ctx, **changes: str) -> str:
    fields = {"name": '"bad-input"', "methods": '["ace"]', "scenes": f'["{ctx.scene}"]', "profile": '"cpu"'}
    fields.update(changes)
    return "".join(f"{k} = {v}\n" for k, v in fields.items() if v is not None)


NUL_NAME = "a\x00b"


def _scene_suite(ctx: Ctx, scene: Path) -> str:
    return _good_suite(ctx, scenes=f'["{scene}"]')


# case -> builder(ctx) -> (argv, text the line must name, regex of the problem)
Case = Callable[[Ctx], tuple[list[str], str, str]]


def _suite_case(problem: str, text: Callable[[Ctx], str | bytes], suffix: str = ".toml") -> Case:
    def build(ctx: Ctx) -> tuple[list[str], str, str]:
        path = ctx.suite(text(ctx), "suite" + suffix)
        return ctx.run(path), str(path), problem

    return build


SUITE_CASES: dict[str, Case] = {
    "unknown suite name": lambda c: (c.run("no-such-suite"), "'no-such-suite'", r"unknown suite .*built-in: "),
    "suite file not found": lambda c: (c.run(c.tmp / "missing.toml"), str(c.tmp / "missing.toml"),
                                       "suite file not found"),
    "TOML syntax error": _suite_case(r"malformed suite file: ", lambda c: 'name = "x"\nmethods = ["ace"\n'),
    "YAML syntax error": _suite_case(r"malformed suite file: ", lambda c: "name: x\nmethods: [ace\n", ".yaml"),
    "YAML not a mapping": _suite_case(r"must hold a mapping", lambda c: "- ace\n- egfs\n", ".yaml"),
    "methods not a list": _suite_case(r"'methods' must be a list", lambda c: _good_suite(c, methods="3")),
    "method not a string": _suite_case(r"'methods' must be a list", lambda c: _good_suite(c, methods='["ace", 1]')),
    "seeds not integers": _suite_case(r"'seeds' must be", lambda c: _good_suite(c, seeds='"two"')),
    "seeds empty": _suite_case(r"'seeds' must be", lambda c: _good_suite(c, seeds="[]")),
    "seeds booleans": _suite_case(r"'seeds' must be", lambda c: _good_suite(c, seeds="[true]")),
    "profile not a name": _suite_case(r"'profile' must be", lambda c: _good_suite(c, profile="1")),
    "name empty": _suite_case(r"'name' must be", lambda c: _good_suite(c, name='""')),
    "unknown key": _suite_case(r"unknown suite key\(s\): metods",
                               lambda c: _good_suite(c, methods=None) + 'metods = ["ace"]\n'),
    "empty methods": _suite_case(r"non-empty list 'methods'", lambda c: _good_suite(c, methods="[]")),
    "no methods": _suite_case(r"non-empty list 'methods'", lambda c: _good_suite(c, methods=None)),
    "empty scenes": _suite_case(r"non-empty list 'scenes'", lambda c: _good_suite(c, scenes="[]")),
    "unknown table": _suite_case(r"unknown table\(s\) cambrige", lambda c: _good_suite(c, tables='["cambrige"]')),
    "unknown slurm key": _suite_case(r"'slurm' accepts only", lambda c: _good_suite(c) + "[slurm]\nnodes = 2\n"),
    "profile_overrides not a table": _suite_case(r"'profile_overrides' must be",
                                                 lambda c: _good_suite(c, profile_overrides="3")),
    "unknown method in suite": lambda c: (c.run(c.suite(_good_suite(c, methods='["ace", "acee"]'))),
                                          "'bad-input'", r"unknown method\(s\) acee; known: "),
    "unknown method on the command line": lambda c: (c.run(c.suite(_good_suite(c)), "--methods", "nope"),
                                                     "'bad-input'", r"unknown method\(s\) nope"),
    "unknown profile": lambda c: (c.run(c.suite(_good_suite(c, profile='"fastest"'))), "'fastest'",
                                  r"unknown profile"),
    "unknown profile field": lambda c: (c.run(c.suite(_good_suite(c) + "[profile_overrides]\nepoch = 2\n")),
                                        "epoch", r"unknown profile field\(s\)"),
    "scene not found": lambda c: (c.run(c.suite(_good_suite(c, scenes=f'["{c.tmp / "nowhere"}"]'))),
                                  str(c.tmp / "nowhere"), r"scene .* not found"),
    "bad synthetic scene spec": lambda c: (c.run(c.suite(_good_suite(c, scenes='["synthetic:"]'))),
                                           "'synthetic:'", r"bad synthetic scene spec"),
    # every key typed and ranged, up front: one line naming the file (and the field), nothing stored
    "profile_overrides sets the name": _suite_case(r"'profile_overrides' cannot set 'name'",
                                                   lambda c: _good_suite(c) + '[profile_overrides]\nname = "mine"\n'),
    "binary suite file": _suite_case(r"not a text file", lambda c: b"\x89PNG\r\n\x1a\n\xff\xfe\x00\x00name"),
    "NUL in the suite name": _suite_case(r"suite name 'a\\x00b' holds control characters",
                                         lambda c: _good_suite(c, name='"a\\u0000b"')),
    "newline in the suite name": _suite_case(r"holds control characters", lambda c: _good_suite(c, name='"a\\nb"')),
    "300-character suite name": _suite_case(r"is 300 characters long; at most 100",
                                            lambda c: _good_suite(c, name='"' + "x" * 300 + '"')),
    "seeds = 2^63": _suite_case(r"'seeds' as a count must be in 1\.\.1000, got 9223372036854775808",
                                lambda c: _good_suite(c, seeds=str(2**63))),
    "seeds = 1e9 (a count that exhausts memory)": _suite_case(r"'seeds' as a count must be in 1\.\.1000",
                                                              lambda c: _good_suite(c, seeds="1000000000")),
    "seeds = 0": _suite_case(r"'seeds' as a count must be in 1\.\.1000, got 0", lambda c: _good_suite(c, seeds="0")),
    "seeds negative count": _suite_case(r"must be in 1\.\.1000, got -3", lambda c: _good_suite(c, seeds="-3")),
    "seed negative": _suite_case(r"'seeds' must lie in 0\.\.2147483647, got -1",
                                 lambda c: _good_suite(c, seeds="[0, -1]")),
    "seed beyond 32 bits": _suite_case(r"'seeds' must lie in 0\.\.2147483647, got 2147483648",
                                       lambda c: _good_suite(c, seeds="[2147483648]")),
    "seed listed twice": _suite_case(r"'seeds' lists seed 1 twice", lambda c: _good_suite(c, seeds="[1, 2, 1]")),
    "seeds a float": _suite_case(r"'seeds' must be a count", lambda c: _good_suite(c, seeds="2.5")),
    "description not a string": _suite_case(r"'description' must be a string",
                                            lambda c: _good_suite(c, description="[1]")),
    "YAML key not a string": _suite_case(r"suite keys must be strings",
                                         lambda c: f"name: x\nmethods: [ace]\nscenes: [{c.scene}]\n1: 2\n", ".yaml"),
    "method name escapes": _suite_case(r"invalid method name '\.\./x'", lambda c: _good_suite(c, methods='["../x"]')),
    "NUL in a scene spec": _suite_case(r"scene 'a\\x00b' is not a usable path",
                                       lambda c: _good_suite(c, scenes='["a\\u0000b"]')),
    "slurm value of the wrong type": _suite_case(r"'slurm\.gpus' must be an integer >= 0, got 'two'",
                                                 lambda c: _good_suite(c) + '[slurm]\ngpus = "two"\n'),
    "slurm time zero": _suite_case(r"'slurm\.time_min' must be an integer >= 1, got 0",
                                   lambda c: _good_suite(c) + "[slurm]\ntime_min = 0\n"),
    "profile_overrides key not a string (YAML)": _suite_case(
        r"'profile_overrides' must be a table", lambda c: f"name: x\nmethods: [ace]\nscenes: [{c.scene}]\n"
                                                          "profile_overrides: {1: 2}\n", ".yaml"),
    "--seeds 0": lambda c: (c.run(c.suite(_good_suite(c)), "--seeds", "0"), "--seeds",
                            r"'seeds' as a count must be in 1\.\.1000, got 0"),
    "--seeds -3": lambda c: (c.run(c.suite(_good_suite(c)), "--seeds", "-3"), "--seeds", r"got -3"),
    "--seeds 10^9": lambda c: (c.run(c.suite(_good_suite(c)), "--seeds", "1000000000"), "--seeds",
                               r"must be in 1\.\.1000"),
    "two scenes of one name": lambda c: (c.run(c.suite(_good_suite(c, scenes=f'["{c.scene}", "{c.twin}"]'))),
                                         "'bad-input'", r"are both named '"),
    "scene.json name with a NUL": lambda c: (c.run(c.suite(_scene_suite(c, c.named_scene(NUL_NAME)))),
                                             str(c.tmp / "named" / "scene.json"), r"holds control characters"),
    "scene.json name of 300 characters": lambda c: (c.run(c.suite(_scene_suite(c, c.named_scene("y" * 300)))),
                                                    str(c.tmp / "named" / "scene.json"), r"is 300 characters long"),
}

#: Profile fields are typed and range-checked: through `scrbench run` with a suite file, one line naming
#: the file and the field.
PROFILE_FIELD_CASES: dict[str, Case] = {
    f"profile field {field} = {value}": _suite_case(
        rf"profile field {field} must be {problem}",
        lambda c, field=field, value=value: _good_suite(c) + f"[profile_overrides]\n{field} = {value}\n")
    for field, value, problem in (
        ("epochs", "-1", r"in \[1, 100000\], got -1"),
        ("image_height", "7", r"in \[16, 4096\], got 7"),
        ("cpu_bf16", '"no"', r"a bool, got 'no'"),
        ("ransac_hypotheses", "0", r"in \[1, 1e\+06\], got 0"),
        ("inlier_threshold_px", "-1", r"in \[0\.001, 10000\], got -1\.0"),
        ("buffer_size", "1.5", r"an int, got 1\.5"),
        ("lr_max", "nan", r"finite, got nan"),
    )
}


def _poses_case(text: str | bytes, problem: str, line: int | None = None, name: str = "poses.txt") -> Case:
    def build(ctx: Ctx) -> tuple[list[str], str, str]:
        path = ctx.poses(text, name)
        return ctx.score(path), f"{path}:{line}" if line else str(path), problem

    return build


CSV_HEAD = "frame,qw,qx,qy,qz,tx,ty,tz\n"
CSV_HEAD_S = "frame,qw,qx,qy,qz,tx,ty,tz,inliers,seconds\n"
def _onnx_case(problem: str, decoder: Callable[[Path], Path] | None, encoder_missing: bool = False) -> Case:
    def build(ctx: Ctx) -> tuple[list[str], str, str]:
        from helpers.onnx_models import build_efficientvit_decoder, build_encoder

        encoder = ctx.tmp / "missing-encoder.onnx" if encoder_missing else build_encoder(ctx.tmp / "encoder.onnx")
        if decoder is None:  # the variables unset
            return ctx.sam(None, None), "SCRBENCH_SAM_ENCODER", problem
        dec = decoder(ctx.tmp)
        if not encoder_missing:
            build_efficientvit_decoder(ctx.tmp / "good-decoder.onnx")
        return ctx.sam(encoder, dec), str(encoder if encoder_missing else dec), problem

    return build


def _garbage(folder: Path) -> Path:
    path = folder / "garbage.onnx"
    path.write_bytes(b"not a model")
    return path


ONNX_CASES: dict[str, Case] = {
    "ONNX decoder with the wrong input names": _onnx_case(
        r"expected efficientvit: image_embeddings, point_coords",
        lambda d: __import__("helpers.onnx_models", fromlist=["x"]).build_efficientvit_decoder(
            d / "wrong.onnx", input_names=("embeddings", "coords", "labels"))),
    "ONNX decoder not a model": _onnx_case(r"cannot load the SAM decoder as ONNX", _garbage),
    "ONNX encoder missing": _onnx_case(r"SAM encoder model not found", lambda d: d / "good-decoder.onnx",
                                       encoder_missing=True),
    "SAM variables unset": _onnx_case(r"needs the SAM encoder and decoder ONNX files", None),
}

POSES_CASES: dict[str, Case] = {
    "unknown frame name": _poses_case(GOOD_POSES + "test-007 1 0 0 0 0 0 0\n", r"unknown frame 'test-007'", 3),
    "mapping frame name": _poses_case("train-001 1 0 0 0 0 0 0\n", r"is a mapping frame, not a query", 1),
    "duplicate name": _poses_case(GOOD_POSES + "test/rgb/test-000.png 1 0 0 0 0 0 0\n",
                                  r"duplicate pose for frame .*test-000.*first on line 1", 3),
    "non-numeric value": _poses_case("test-000 1 0 0 zero 0 0 0\n", r"qz is not a number: 'zero'", 1),
    "NaN in the quaternion": _poses_case("test-000 nan 0 0 0 0 0 0\n", r"pose is partly NaN", 1),
    "infinite translation": _poses_case("test-000 1 0 0 0 inf 0 0\n", r"pose has infinite values", 1),
    "quaternion not unit": _poses_case("test-000 2 0 0 0 0 0 0\n", r"quaternion norm is 2, not 1", 1),
    "zero quaternion": _poses_case("test-000 0 0 0 0 0 0 0\n", r"quaternion norm is 0, not 1", 1),
    "truncated line": _poses_case(GOOD_POSES + "test-001 1 0 0\n", r"expected 'name qw qx qy qz tx ty tz", 3),
    "CSV lacks a column": _poses_case("frame,qw,qx,qy,qz,tx,ty\ntest-000,1,0,0,0,0,0\n",
                                      r"CSV header lacks column\(s\) tz", 1, "poses.csv"),
    "CSV NaN quaternion": _poses_case(CSV_HEAD + "test-000,nan,0,0,0,1,2,3\n", r"pose is partly empty/NaN", 2,
                                      "poses.csv"),
    "CSV non-numeric": _poses_case(CSV_HEAD + "test-000,1,0,0,0,1,2,x\n", r"tz is not a number: 'x'", 2,
                                   "poses.csv"),
    "CSV duplicate name": _poses_case(CSV_HEAD + "test-001,1,0,0,0,0,0,0\ntest-001,1,0,0,0,0,0,1\n",
                                      r"duplicate pose for frame", 3, "poses.csv"),
    "binary file": _poses_case(b"\x89PNG\r\n\x1a\n\xff\xfe\x00", r"not a text file", None),
    "poses file not found": lambda c: (c.score(c.tmp / "gone.txt"), str(c.tmp / "gone.txt"),
                                       r"poses file not found"),
    "CSV seconds = nan": _poses_case(CSV_HEAD_S + "test-000,1,0,0,0,0,0,0,5,nan\n",
                                     r"seconds must be a finite number >= 0, got 'nan'", 2, "poses.csv"),
    "CSV seconds = inf": _poses_case(CSV_HEAD_S + "test-000,1,0,0,0,0,0,0,5,inf\n", r"seconds must be a finite", 2,
                                     "poses.csv"),
    "CSV seconds negative": _poses_case(CSV_HEAD_S + "test-000,1,0,0,0,0,0,0,5,-1\n", r"got '-1'", 2, "poses.csv"),
    "CSV inliers = inf": _poses_case(CSV_HEAD_S + "test-000,1,0,0,0,0,0,0,inf,0.1\n",
                                     r"inliers must be a whole number in 0\.\.2147483647, got 'inf'", 2, "poses.csv"),
    "CSV inliers huge": _poses_case(CSV_HEAD_S + "test-000,1,0,0,0,0,0,0,1e30,0.1\n", r"got '1e30'", 2, "poses.csv"),
    "CSV inliers negative": _poses_case(CSV_HEAD_S + "test-000,1,0,0,0,0,0,0,-4,0.1\n", r"got '-4'", 2, "poses.csv"),
    "CSV inliers not whole": _poses_case(CSV_HEAD_S + "test-000,1,0,0,0,0,0,0,2.5,0.1\n", r"got '2\.5'", 2,
                                         "poses.csv"),
    "ACE inliers huge": _poses_case("test-000 1 0 0 0 0 0 0 0.1 0.2 99999999999999999999999\n",
                                    r"inliers must be a whole number", 1),
    "CSV with a NUL": _poses_case(CSV_HEAD + "test-000,1,0,0,0,0,0,\x000\n", r"malformed CSV|not a number", 2,
                                  "poses.csv"),
    "empty poses file": _poses_case("", r"holds no poses .*--allow-empty"),
    "only comments": _poses_case("# poses\n\n# none\n", r"holds no poses"),
    "newlines past the line cap": _poses_case("\n" * 200, r"more than 120 lines"),
    "a line past the length cap": _poses_case("test-000 " + "1" * (70 << 10) + "\n", r"line is longer than 65536 bytes",
                                              1),
    "file past the size cap (sparse)": lambda c: (c.score(_sparse(c.tmp / "big.txt", 100 << 20)),
                                                  str(c.tmp / "big.txt"),
                                                  r"file is too large \(104857600 bytes; at most 67108864\)"),
    # a folder is a set of poses files (scrbench score --poses DIR): without --method-from it cannot be named
    "poses file is a folder": lambda c: (c.score(_folder(c.tmp / "poses-dir")), str(c.tmp / "poses-dir"),
                                         r"a folder of poses files needs --method-from PATTERN"),
    "--method with a newline": lambda c: (c.score(c.poses(GOOD_POSES), "--method", "a\nb"), "'a\\nb'",
                                          r"method name .* holds control characters"),
    "--suite of 300 characters": lambda c: (c.score(c.poses(GOOD_POSES), "--suite", "s" * 300), "ssss",
                                            r"is 300 characters long"),
}


def _sparse(path: Path, size: int) -> Path:
    with open(path, "wb") as fh:
        fh.truncate(size)
    return path


def _folder(path: Path) -> Path:
    path.mkdir()
    return path


def _not_a_database(path: Path) -> None:
    path.write_text("run_id,method\n1,ace\n")


def _newer_schema(path: Path) -> None:
    from scrbench.benchmark.results.store import SCHEMA_VERSION, ResultStore

    ResultStore(path).close()
    db = sqlite3.connect(path)
    db.execute("PRAGMA journal_mode = DELETE")  # one self-contained file, so its hash says it all
    with db:
        db.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION + 1),))
    db.close()


def _foreign_database(path: Path) -> None:
    db = sqlite3.connect(path)
    with db:
        db.execute("CREATE TABLE photos (id INTEGER PRIMARY KEY, name TEXT)")
    db.close()


def _truncated_database(path: Path) -> None:
    _newer_schema(path)
    db = sqlite3.connect(path)
    with db:
        db.execute("UPDATE meta SET value = '1' WHERE key = 'schema_version'")
    db.close()
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


STORES: dict[str, tuple[Callable[[Path], None], str]] = {
    "not a database": (_not_a_database, r"not a SQLite database"),
    "newer schema": (_newer_schema, r"schema version \d+, newer than this scrbench's"),
    "foreign database": (_foreign_database, r"without scrbench tables"),
    "truncated database": (_truncated_database, r"corrupt|malformed|cannot open"),
}
STORE_COMMANDS: dict[str, Callable[[Ctx], list[str]]] = {
    "run": lambda c: c.run(c.suite(_good_suite(c))),
    "runs": lambda c: ["runs", "--store", str(c.store)],
    "tables": lambda c: ["tables", "--store", str(c.store), "--out", str(c.tmp / "tables")],
    "score": lambda c: c.score(c.poses(GOOD_POSES)),
    "report": lambda c: ["report", "external", "--store", str(c.store), "--out", str(c.tmp / "report")],
    "compare": lambda c: ["compare", str(c.good), str(c.store)],
}


def _store_case(kind: str, command: str) -> Case:
    make, problem = STORES[kind]

    def build(ctx: Ctx) -> tuple[list[str], str, str]:
        ctx.store.unlink(missing_ok=True)
        make(ctx.store)
        return STORE_COMMANDS[command](ctx), str(ctx.store), problem

    return build


STORE_CASES: dict[str, Case] = {f"store {kind} / {cmd}": _store_case(kind, cmd) for kind in STORES
                                for cmd in STORE_COMMANDS}
CASES: dict[str, Case] = {**SUITE_CASES, **PROFILE_FIELD_CASES, **POSES_CASES, **STORE_CASES, **ONNX_CASES}


# -- fixtures ------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("scene")
    write_ace_scene(root, n_train=3, n_test=2)
    return root


@pytest.fixture(scope="module")
def good_store(tmp_path_factory, scene) -> Path:
    """A store holding one run (an imported poses file), made once; each test gets a copy."""
    folder = tmp_path_factory.mktemp("store")
    poses = folder / "poses.txt"
    poses.write_text(GOOD_POSES)
    store = folder / "db.sqlite"
    assert main(["score", "--scene", str(scene), "--poses", str(poses), "--store", str(store), "--json"]) == 0
    assert not Path(f"{store}-wal").exists()  # closed: the WAL is folded in, the file alone is the store
    return store


@pytest.fixture
def ctx(tmp_path, scene, good_store, monkeypatch) -> Ctx:
    store, good = tmp_path / "db.sqlite", tmp_path / "good.sqlite"
    store.write_bytes(good_store.read_bytes())
    good.write_bytes(good_store.read_bytes())
    return Ctx(tmp_path, scene, store, good, monkeypatch)


def _digest(path: Path) -> str | None:
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None


def _store_files(store: Path) -> dict[str, str | None]:
    """The store and its WAL: a change to either is a change to the store."""
    return {suffix: _digest(Path(f"{store}{suffix}")) for suffix in ("", "-wal")}


# -- the corpus ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_is_one_line_and_leaves_the_store_alone(case, ctx, capsys):
    argv, named, problem = CASES[case](ctx)
    before = _store_files(ctx.store)
    status = main(argv)
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert status != 0, captured
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("error: ") and named in lines[0], lines[0]
    assert re.search(problem, lines[0]), lines[0]
    assert "Traceback" not in captured.err + captured.out
    wal = _store_files(ctx.store)["-wal"]
    assert _store_files(ctx.store)[""] == before[""], "the store file changed"
    assert wal in (before["-wal"], None) or os.path.getsize(f"{ctx.store}-wal") == 0, "the store's WAL grew"
    # --debug shows the traceback: the exception propagates instead of becoming one line
    with pytest.raises(ScrbenchError, match=re.escape(named)):
        main(["--debug", *argv])
    capsys.readouterr()


def test_failed_run_creates_no_store(ctx, capsys):
    """A suite that cannot start leaves no empty database behind where there was none."""
    ctx.store.unlink()
    assert main(ctx.run(ctx.suite(_good_suite(ctx, methods='["acee"]')))) == 2
    assert "unknown method" in capsys.readouterr().err
    assert not ctx.store.exists()


def test_corpus_size():
    """Pin the corpus sizes, so that a case dropped by accident is noticed."""
    assert (len(SUITE_CASES), len(PROFILE_FIELD_CASES), len(POSES_CASES), len(STORE_CASES),
            len(ONNX_CASES)) == (51, 7, 32, 24, 4)


def test_debug_flag_prints_the_traceback_in_a_real_process(ctx):
    """In a subprocess, as a user runs it: one line without ``--debug``, the traceback with it."""
    path = ctx.suite('name = "x"\nmethods = ["ace"\n')
    argv = [sys.executable, "-m", "scrbench.benchmark.cli", *ctx.run(path)]
    plain = subprocess.run(argv, capture_output=True, text=True, cwd=ctx.tmp, timeout=120)
    assert plain.returncode == 2
    assert plain.stderr.strip().count("\n") == 0 and str(path) in plain.stderr
    assert "Traceback" not in plain.stderr
    debug = subprocess.run([*argv[:3], "--debug", *argv[3:]], capture_output=True, text=True, cwd=ctx.tmp,
                           timeout=120)
    assert debug.returncode != 0
    assert "Traceback (most recent call last)" in debug.stderr and "DataError" in debug.stderr


# -- files that are not what they seem: FIFOs, folders, files in the way ---------------------------------

def _fifo_scene(ctx: Ctx) -> Path:
    root = ctx.tmp / "fifo-scene"
    shutil.copytree(ctx.scene, root)
    (root / "scene.json").unlink(missing_ok=True)
    os.mkfifo(root / "scene.json")
    return root


FIFO_CASES: dict[str, Callable[[Ctx], tuple[list[str], Path]]] = {
    "scene.json under check": lambda c: (["check", str(s := _fifo_scene(c)), "--quiet"], s / "scene.json"),
    "scene.json under run": lambda c: (c.run(c.suite(_scene_suite(c, s := _fifo_scene(c)))), s / "scene.json"),
    "scene.json under score": lambda c: (["score", "--scene", str(s := _fifo_scene(c)), "--poses",
                                          str(c.poses(GOOD_POSES)), "--store", str(c.store)], s / "scene.json"),
    "poses file under score": lambda c: (c.score(p := _mkfifo(c.tmp / "poses.txt")), p),
    "suite file under run": lambda c: (c.run(p := _mkfifo(c.tmp / "fifo-suite.toml")), p),
}


def _mkfifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


@pytest.mark.parametrize("case", list(FIFO_CASES))
def test_a_fifo_is_refused_not_waited_for(case, ctx):
    """A FIFO where a file belongs: opening one for reading waits for a writer forever. In a real
    process with a timeout, so that the old behaviour (a hang) fails the test instead of hanging it."""
    argv, fifo = FIFO_CASES[case](ctx)
    before = _store_files(ctx.store)
    out = run_cli(argv, ctx.tmp, timeout=60)
    lines = out.stderr.strip().splitlines()
    assert out.returncode != 0 and len(lines) == 1, out.stderr
    assert lines[0] == f"error: {fifo}: not a regular file (a pipe, socket or device)", lines[0]
    assert _store_files(ctx.store) == before


STORE_PATH_COMMANDS: dict[str, Callable[[Ctx, Path], list[str]]] = {
    "run": lambda c, s: ["run", "--suite", str(c.suite(_good_suite(c))), "--store", str(s), "--out",
                         str(c.tmp / "out"), "--no-report"],
    "score": lambda c, s: ["score", "--scene", str(c.scene), "--poses", str(c.poses(GOOD_POSES)), "--store", str(s)],
    "runs": lambda c, s: ["runs", "--store", str(s)],
    "tables": lambda c, s: ["tables", "--store", str(s), "--out", str(c.tmp / "t")],
    "report": lambda c, s: ["report", "external", "--store", str(s), "--out", str(c.tmp / "r")],
    "export": lambda c, s: ["export", str(c.tmp / "x.csv"), "--store", str(s)],
    "compare": lambda c, s: ["compare", str(c.good), str(s)],
}


@pytest.mark.parametrize("command", list(STORE_PATH_COMMANDS))
def test_a_store_that_is_a_folder_is_one_line(command, ctx, capsys):
    """click's own check of --store (a folder) used to print three lines of usage; every command now
    says it in one."""
    folder = ctx.tmp / "store-dir"
    folder.mkdir()
    status = main(STORE_PATH_COMMANDS[command](ctx, folder))
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert status == 2 and len(lines) == 1, err
    # (compare checks its arguments itself: "results database not found")
    assert lines[0].startswith("error: ") and "store-dir" in lines[0], lines[0]
    assert "director" in lines[0] or (command == "compare" and "not found" in lines[0]), lines[0]
    assert "Traceback" not in err and list(folder.iterdir()) == []


@pytest.mark.parametrize("command", ["run", "score"])
def test_a_store_under_a_regular_file_is_one_line(command, ctx, capsys):
    blocker = ctx.tmp / "blocker"
    blocker.write_text("a file, not a folder")
    status = main(STORE_PATH_COMMANDS[command](ctx, blocker / "db.sqlite"))
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1, err
    assert f"{blocker / 'db.sqlite'}: cannot create the results database: {blocker} is a file" in err, err
    assert blocker.read_text() == "a file, not a folder"


OUT_COMMANDS: dict[str, Callable[[Ctx, Path], list[str]]] = {
    "run": lambda c, out: ["run", "--suite", str(c.suite(_good_suite(c))), "--store", str(c.store), "--out",
                           str(out), "--no-report"],
    "tables": lambda c, out: ["tables", "--store", str(c.store), "--out", str(out), "--imported"],
    "report": lambda c, out: ["report", "external", "--store", str(c.store), "--out", str(out)],
}


@pytest.mark.parametrize("command", list(OUT_COMMANDS))
@pytest.mark.parametrize("where", ["out is a file", "out under a file"])
def test_out_where_a_file_is_is_one_line(command, where, ctx, capsys):
    blocker = ctx.tmp / "blocker"
    blocker.write_text("keep me")
    out = blocker if where == "out is a file" else blocker / "out"
    before = _store_files(ctx.store)
    status = main(OUT_COMMANDS[command](ctx, out))
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert status != 0 and len(lines) == 1, err
    assert lines[0].startswith("error: ") and str(blocker) in lines[0] and "Traceback" not in err, lines[0]
    assert blocker.read_text() == "keep me" and _store_files(ctx.store) == before


# -- stores: read-only folders, older schemas ------------------------------------------------------------

READ_COMMANDS: dict[str, Callable[[Ctx], list[str]]] = {
    "runs": lambda c: ["runs", "--store", str(c.store), "--json"],
    "tables": lambda c: ["tables", "--store", str(c.store), "--out", str(c.tmp.parent / f"{c.tmp.name}-tables")],
    "report": lambda c: ["report", "external", "--store", str(c.store), "--out",
                         str(c.tmp.parent / f"{c.tmp.name}-report")],
    "export": lambda c: ["export", str(c.tmp.parent / f"{c.tmp.name}-x.csv"), "--store", str(c.store)],
    "compare": lambda c: ["compare", str(c.good), str(c.store)],
}


@contextlib.contextmanager
def read_only_folder(ctx: Ctx, how: str) -> Iterator[None]:
    """The store's folder made read-only. As root, chmod does not stop writes: "bind" mounts the
    folder read-only over itself (skipped where mounting is not allowed: that needs root), and
    "simulated" makes ``os.access`` report the folder and the store not writable and lets SQLite open
    the store only the way a read-only folder lets it: read-only and immutable (any other open fails
    with "unable to open database file", as it does there)."""
    if how == "bind":
        if not _mount_bind_ro(ctx.tmp):
            pytest.skip("cannot make a read-only bind mount here (needs root and mount)")
        try:
            yield
        finally:
            subprocess.run(["umount", str(ctx.tmp)], check=True)
        return
    real_access, real_connect = os.access, sqlite3.connect
    uri = ctx.store.resolve().as_uri()

    def connect(database, *args, **kwargs):
        # as in a read-only folder: only an immutable read-only open succeeds (WAL cannot make its files)
        text = str(database)
        if Path(text.split("?")[0].removeprefix("file:")).resolve() == ctx.store.resolve() and not (
                text.startswith(uri) and "mode=ro" in text and "immutable=1" in text):
            raise sqlite3.OperationalError("unable to open database file")
        return real_connect(database, *args, **kwargs)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(os, "access", lambda p, mode, *a, **k: False if (mode & os.W_OK) and Path(p).resolve() in (
            ctx.tmp.resolve(), ctx.store.resolve()) else real_access(p, mode, *a, **k))
        patch.setattr(sqlite3, "connect", connect)
        yield


def _mount_bind_ro(folder: Path) -> bool:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    done = subprocess.run(["mount", "--bind", str(folder), str(folder)], capture_output=True)
    if done.returncode != 0:
        return False
    if subprocess.run(["mount", "-o", "remount,bind,ro", str(folder)], capture_output=True).returncode != 0:
        subprocess.run(["umount", str(folder)], capture_output=True)
        return False
    return True


@pytest.mark.parametrize("how", ["simulated", "bind"])
@pytest.mark.parametrize("command", list(READ_COMMANDS))
def test_read_only_commands_read_a_store_in_a_read_only_folder(command, how, ctx, capsys):
    """runs, tables, report, export and compare read a store whose folder cannot be written (SQLite's
    WAL would need to create its shared-memory file there: the store is opened immutable)."""
    before = _store_files(ctx.store)
    argv = READ_COMMANDS[command](ctx)
    with read_only_folder(ctx, how):
        status = main(argv)
    captured = capsys.readouterr()
    assert status == 0, captured.err
    assert "Traceback" not in captured.err
    if command == "runs":
        assert [r["method"] for r in json.loads(captured.out)] == ["external"]
    assert _store_files(ctx.store) == before
    assert sorted(p.name for p in ctx.tmp.iterdir() if p.name.startswith("db.sqlite")) == ["db.sqlite"]


@pytest.mark.parametrize("how", ["simulated", "bind"])
@pytest.mark.parametrize("command", ["run", "score"])
def test_writing_to_a_read_only_store_is_one_line_naming_the_cause(command, how, ctx, capsys):
    before = _store_files(ctx.store)
    argv = STORE_PATH_COMMANDS[command](ctx, ctx.store)
    with read_only_folder(ctx, how):
        status = main(argv)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert status == 2 and len(lines) == 1, err
    assert lines[0].startswith(f"error: {ctx.store}: results database is read-only"), lines[0]
    assert _store_files(ctx.store) == before


def _version_1_store(path: Path, scene: Path) -> int:
    """A store as schema version 1 wrote it (no scene fingerprints), holding one done run."""
    db = sqlite3.connect(path)
    db.executescript("""
        CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
        CREATE TABLE runs (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            suite TEXT NOT NULL, method TEXT NOT NULL, family TEXT NOT NULL,
            config TEXT NOT NULL, config_hash TEXT NOT NULL,
            scene TEXT NOT NULL, dataset TEXT NOT NULL, seed INTEGER NOT NULL,
            profile TEXT NOT NULL, code_version TEXT NOT NULL, device TEXT NOT NULL, host TEXT NOT NULL,
            backbone TEXT, started_at REAL NOT NULL, finished_at REAL NOT NULL,
            status TEXT NOT NULL CHECK (status IN ('done', 'failed')), error TEXT,
            mapping_s REAL, model_bytes INTEGER, scene_path TEXT, extra TEXT NOT NULL DEFAULT '{}'
        );
        CREATE UNIQUE INDEX runs_done_key ON runs (suite, method, config_hash, scene, seed) WHERE status = 'done';
        CREATE INDEX runs_key ON runs (suite, method, config_hash, scene, seed);
        CREATE TABLE queries (
            run_id INTEGER NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
            idx INTEGER NOT NULL, frame_id TEXT NOT NULL,
            est_c2w BLOB, gt_c2w BLOB NOT NULL,
            t_err_m REAL, r_err_deg REAL, inliers INTEGER NOT NULL, seconds REAL NOT NULL,
            PRIMARY KEY (run_id, idx)
        );
        CREATE TABLE summaries (
            run_id INTEGER NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
            key TEXT NOT NULL, value REAL,
            PRIMARY KEY (run_id, key)
        );
        INSERT INTO meta VALUES ('schema_version', '1');
    """)
    eye = np.eye(4).astype("<f8").tobytes()
    with db:
        cur = db.execute("INSERT INTO runs (suite, method, family, config, config_hash, scene, dataset, seed, profile, "
                         "code_version, device, host, started_at, finished_at, status, scene_path) VALUES "
                         "('old', 'ace', 'ace', '{}', 'h1', 'scene', 'ace', 0, 'cpu', '0.1.0', 'cpu', 'h', 1, 2, "
                         "'done', ?)", (str(scene),))
        run_id = cur.lastrowid
        db.execute("INSERT INTO queries VALUES (?, 0, 'test-000', ?, ?, 0.0, 0.0, 10, 0.1)", (run_id, eye, eye))
        db.execute("INSERT INTO summaries VALUES (?, 'median_t_cm', 0.0)", (run_id,))
        db.execute("INSERT INTO summaries VALUES (?, 'n_queries', 1)", (run_id,))
    db.execute("PRAGMA journal_mode = DELETE")
    db.close()
    return int(run_id)


def test_a_version_1_store_is_migrated_in_place_and_keeps_its_runs(ctx):
    from scrbench.benchmark.results.store import SCHEMA_VERSION, ResultStore

    store = ctx.tmp / "old.sqlite"
    run_id = _version_1_store(store, ctx.scene)
    with ResultStore(store) as db:
        runs = db.runs()
        assert runs["run_id"].tolist() == [run_id] and runs.iloc[0]["scene_fingerprint"] == ""
        assert runs.iloc[0]["median_t_cm"] == 0.0 and len(db.queries(run_id)) == 1
        assert db.has_done("old", "ace", "h1", "scene", 0)
    raw = sqlite3.connect(store)
    try:
        assert raw.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0] == str(SCHEMA_VERSION)
        assert raw.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        index = raw.execute("SELECT sql FROM sqlite_master WHERE name = 'runs_done_key'").fetchone()[0]
        assert "scene_fingerprint" in index
    finally:
        raw.close()
    # a later run of the same job on a fingerprinted scene is a new done run beside the old one
    from helpers.store import make_results, make_run

    with ResultStore(store) as db:
        new = db.record(make_run(suite="old", config_hash="h1", scene="scene", scene_fingerprint="f" * 16),
                        make_results(n=3), {"median_t_cm": 1.0})
        assert new != run_id and db.done_run_id("old", "ace", "h1", "scene", 0, "f" * 16) == new
        assert db.done_run_id("old", "ace", "h1", "scene", 0, "") == run_id


@pytest.mark.parametrize("how", ["simulated", "bind"])
def test_a_version_1_store_in_a_read_only_folder_is_read_without_migrating(how, ctx, capsys):
    ctx.store.unlink()
    run_id = _version_1_store(ctx.store, ctx.scene)
    before = _store_files(ctx.store)
    with read_only_folder(ctx, how):
        assert main(["runs", "--store", str(ctx.store), "--json"]) == 0
    assert [r["run_id"] for r in json.loads(capsys.readouterr().out)] == [run_id]
    assert _store_files(ctx.store) == before


@pytest.mark.parametrize("shm", ["with its shared-memory file", "without it"])
def test_a_read_only_store_with_an_unmerged_wal(shm, ctx, capsys):
    """A store whose WAL still holds runs (its writer died before merging them), in a read-only folder:
    read through the shared-memory file when it is there (those runs included), refused with one
    line when it is not (reading it immutable would silently miss the runs). A real read-only bind
    mount: simulating it would let SQLite create the shared-memory file."""
    from scrbench.benchmark.results.store import ResultStore

    live = ctx.tmp / "live"
    live.mkdir()
    writer = ResultStore(live / "db.sqlite")
    writer._conn.execute("PRAGMA wal_autocheckpoint = 0")
    from helpers.store import make_results, make_run

    run_id = writer.record(make_run(), make_results(n=3), {"median_t_cm": 1.0})
    frozen = ctx.tmp / "frozen"
    frozen.mkdir()
    for suffix in ("", "-wal") + (("-shm",) if shm.startswith("with ") else ()):
        shutil.copyfile(f"{live / 'db.sqlite'}{suffix}", f"{frozen / 'db.sqlite'}{suffix}")
    writer.close()
    assert (frozen / "db.sqlite-wal").stat().st_size > 0
    if not _mount_bind_ro(frozen):
        pytest.skip("cannot make a read-only bind mount here (needs root and mount)")
    try:
        status = main(["runs", "--store", str(frozen / "db.sqlite"), "--json"])
        captured = capsys.readouterr()
    finally:
        subprocess.run(["umount", str(frozen)], check=True)
    if shm.startswith("with "):
        assert status == 0, captured.err
        assert [r["run_id"] for r in json.loads(captured.out)] == [run_id]
    else:
        lines = captured.err.strip().splitlines()
        assert status == 2 and len(lines) == 1, captured.err
        assert "runs in its WAL file not yet merged" in lines[0] and str(frozen / "db.sqlite") in lines[0]


def test_format_detection_obeys_the_line_cap(tmp_path):
    """Finding the first line of a file of newlines stops at the scene's line cap too (it once read
    up to ten million lines first)."""
    from scrbench.benchmark.results.external import detect_format
    from scrbench.errors import DataError

    path = tmp_path / "blank.txt"
    path.write_text("\n" * 50)
    with pytest.raises(DataError, match=r"more than 20 lines"):
        detect_format(path, max_lines=20)
