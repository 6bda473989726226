"""Backbones and mask expanders are pluggable like methods: a package installed with pip that declares
an entry point in ``scrbench.backbones`` or ``scrbench.expanders`` is found by the registry, listed next
to the built-ins, and used by name (a suite's ``backbone`` profile override maps a scene with it)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from helpers.cli import run_cli
from helpers.plugins import build_wheel, install
from helpers.profiles import tiny_overrides_toml

from scrbench.datasets import synthetic

PLUGIN = '''
"""A stride-8 average-pooling backbone and a whole-image expander, as a third party would write them."""
import numpy as np
import torch

from scrbench.methods.common.backbones import Backbone
from scrbench.methods.egfs.expanders import MaskExpander


class PooledGray(Backbone):
    name = "pooled-gray"
    feature_dim = 8

    def forward(self, images):
        pooled = torch.nn.functional.avg_pool2d(images, 8, 8, ceil_mode=True)
        return torch.cat([pooled * (k + 1) for k in range(self.feature_dim)], dim=1)


def create_backbone(weights, device):
    return PooledGray()


class Everything(MaskExpander):
    name = "everything"

    def __init__(self, keep=1.0):
        self.keep = keep

    def _expand(self, image, points):
        return np.ones(image.shape[:2], dtype=bool)
'''


@pytest.fixture(scope="module")
def plugin_env(tmp_path_factory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("parts")
    wheel = build_wheel(root, "scrbench-parts", {"scrbench_parts.py": PLUGIN},
                        {"scrbench.backbones": {"pooled-gray": "scrbench_parts:create_backbone"},
                         "scrbench.expanders": {"everything": "scrbench_parts:Everything"}})
    return install(wheel, root / "site")


def _python(code: str, env: dict[str, str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], env=env, cwd=cwd, capture_output=True, text=True,
                          timeout=600)


def test_installed_backbone_and_expander_are_registered(plugin_env, tmp_path):
    out = _python(
        "import json, numpy as np, torch\n"
        "from scrbench.methods.common.backbones import BACKBONES, create_backbone\n"
        "from scrbench.methods.egfs.expanders import EXPANDERS, create_expander\n"
        "b = create_backbone('pooled-gray')\n"
        "grid = b(torch.rand(1, 1, 20, 33))\n"
        "mask = create_expander('everything', keep=0.5).expand(np.zeros((5, 7), np.uint8), np.ones((1, 2)))\n"
        "print(json.dumps({'backbones': BACKBONES.origins(), 'expanders': EXPANDERS.origins(),\n"
        "                  'grid': list(grid.shape), 'mask': [int(mask.sum()), list(mask.shape)]}))\n",
        plugin_env, tmp_path)
    assert out.returncode == 0, out.stderr
    found = json.loads(out.stdout)
    assert found["backbones"]["pooled-gray"] == "plugin:scrbench_parts:create_backbone"
    assert found["backbones"]["ace"] == found["backbones"]["xfeat"] == "builtin"
    assert found["expanders"]["everything"] == "plugin:scrbench_parts:Everything"
    assert found["expanders"]["segments"] == "builtin"
    assert found["grid"] == [1, 8, 3, 5] and found["mask"] == [35, [5, 7]]


def test_a_suite_maps_with_a_plugin_backbone(plugin_env, tmp_path):
    scene = synthetic.generate_scene("indoor", tmp_path / "scene", seed=2, progress=False,
                                     config=synthetic.SyntheticConfig(width=64, height=48, n_mapping=6, n_query=2))
    suite = tmp_path / "suite.toml"
    suite.write_text(f'name = "parts"\nmethods = ["ace"]\nscenes = ["{scene}"]\nprofile = "cpu"\n'
                     + tiny_overrides_toml(backbone="pooled-gray").replace('= pooled-gray', '= "pooled-gray"'))
    out = run_cli(["run", "--suite", str(suite), "--store", str(tmp_path / "db.sqlite"), "--out",
                   str(tmp_path / "out"), "--json", "--no-report"], tmp_path, plugin_env)
    assert out.returncode == 0, out.stdout[-2000:]
    (row,) = json.loads(out.stdout)
    assert row["status"] == "done"
    from scrbench.benchmark.results.store import ResultStore

    with ResultStore(tmp_path / "db.sqlite") as db:
        run = db.run(row["run_id"])
    assert run["backbone"] == "pooled-gray" and run["config"]["config"]["backbone"] == "pooled-gray"
