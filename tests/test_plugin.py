"""The plugin API end to end: the README's example package (an SCR method on the shared core with a
profile field of its own) is built into a wheel, installed with pip into a separate folder, then
listed by `scrbench methods` and run in a user suite that sets its field, in subprocesses so the
entry point is discovered the way a user's install would be."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from helpers.cli import run_cli
from helpers.plugins import build_wheel, install
from helpers.profiles import tiny_overrides_toml

from scrbench.benchmark.results.store import ResultStore
from scrbench.datasets import synthetic

REPO = Path(__file__).resolve().parents[1]


def _readme_blocks() -> tuple[str, str]:
    text = (REPO / "README.md").read_text()
    section = text.split("<!-- plugin-example:start -->")[1].split("<!-- plugin-example:end -->")[0]
    python = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    toml = re.search(r"```toml\n(.*?)```", section, re.S).group(1)
    return python, toml


def _build_wheel(folder: Path) -> Path:
    module, pyproject = _readme_blocks()
    entry = re.search(r"^(\S+)\s*=\s*\"(scrbench_hardrows:\w+)\"", pyproject, re.M)
    assert entry, "README's plugin pyproject must declare the entry point"
    return build_wheel(folder, "scrbench-hardrows", {"scrbench_hardrows.py": module},
                       {"scrbench.methods": {entry.group(1): entry.group(2)}})


@pytest.fixture(scope="module")
def plugin_env(tmp_path_factory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("plugin")
    env = install(_build_wheel(root), root / "site")
    env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    return env


def test_installed_plugin_is_listed(plugin_env, tmp_path):
    out = run_cli(["methods", "--json"], tmp_path, plugin_env)
    assert out.returncode == 0, out.stderr
    found = json.loads(out.stdout)
    assert found["hard-rows"].startswith("plugin:scrbench_hardrows")
    assert "ace" in found and found["ace"] == "builtin"


def test_plugin_runs_in_a_user_suite_with_its_own_profile_field(plugin_env, tmp_path):
    scene = synthetic.generate_scene("outdoor", tmp_path / "scene", seed=1,
                                     config=synthetic.SyntheticConfig(width=64, height=48, n_mapping=12,
                                                                      n_query=4))
    suite = tmp_path / "suite.toml"
    suite.write_text(f'name = "plugin-check"\nmethods = ["hard-rows"]\nscenes = ["{scene}"]\nprofile = "quick"\n'
                     + tiny_overrides_toml() + "[profile_overrides.hard-rows]\nerror_power = 2.0\n")
    store = tmp_path / "db.sqlite"
    args = ["run", "--suite", str(suite), "--store", str(store), "--out", str(tmp_path / "out"), "--json",
            "--no-report", "--jobs", "1"]
    out = run_cli(args, tmp_path, plugin_env)
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)
    assert [(r["method"], r["status"]) for r in rows] == [("hard-rows", "done")]
    assert rows[0]["median_t_cm"] is not None
    # the field reached the method: hashed under its key, recorded as the user's choice
    run = ResultStore(store).runs().iloc[0]
    assert run["family"] == "hard-rows"
    assert run["config"]["config"]["profile"]["hard-rows.error_power"] == 2.0
    assert "hard-rows.error_power" in run["config"]["provenance"]["profile_overrides"]
    rerun = json.loads(run_cli(args, tmp_path, plugin_env).stdout)
    assert rerun[0]["status"] == "cached" and rerun[0]["run_id"] == rows[0]["run_id"]
    # another value of its field is another configuration (a new run, not the cached one)
    other = run_cli([*args, "--set", "hard-rows.error_power=0", "--name", "plugin-check-flat"], tmp_path, plugin_env)
    assert other.returncode == 0, other.stderr
    assert json.loads(other.stdout)[0]["status"] == "done"
    runs = ResultStore(store).runs().set_index("suite")
    assert runs.loc["plugin-check-flat", "config"]["config"]["profile"]["hard-rows.error_power"] == 0
    assert runs.loc["plugin-check-flat", "config_hash"] != runs.loc["plugin-check", "config_hash"]


def test_a_plugin_field_out_of_range_is_one_line(plugin_env, tmp_path):
    scene = synthetic.generate_scene("outdoor", tmp_path / "scene", seed=1,
                                     config=synthetic.SyntheticConfig(width=64, height=48, n_mapping=4, n_query=2))
    args = ["run", "--methods", "hard-rows", "--scenes", str(scene), "--profile", "quick",
            "--set", "hard-rows.error_power=9", "--store", str(tmp_path / "db.sqlite"), "--out", str(tmp_path / "o")]
    out = run_cli(args, tmp_path, plugin_env)
    assert out.returncode != 0
    assert "hard-rows.error_power must be in [0, 4], got 9" in out.stderr
    assert "Traceback" not in out.stderr
