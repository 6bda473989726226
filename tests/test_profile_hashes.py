"""Configuration hashes of every built-in method under each built-in profile, pinned.

The hash keys cached results (``runner._cache_lookup``) and stored model folders, so a refactor of
where configuration fields live (the common profile, a method family's own fields) must not move a
single one: these values were computed on the code before method-owned configuration existed. The
harness version is fixed here (the real hash also covers ``__version__``, which changes on purpose
with a release); what is pinned is the identity a method hashes. Also pinned: overrides by their
flat names (a suite's ``[profile_overrides]``) and the provenance they record.

A deliberate change of a method's configuration updates its pins in the same commit, saying why:
``egfs-nomask-noconf`` became EGFS's schedule without masks and confidence (commit 9e34880, no
longer ACE itself), so its three pins are those of that change. Pixel thresholds scale with the
image height (``methods.common.pixels``): every ``cpu`` and ``quick`` pin moved with the scale factor
now in their identity (``paper``'s, at 480 px, did not), and the methods that expand masks with SAM
name how SAM combines the prompts (``expander_options.prompts``), which moved their ``paper`` pins;
the provenance pins gained ``pixel_scale`` (and ``expander_prompts`` where SAM expands).
"""

from __future__ import annotations

import pytest

from scrbench.methods.base import config_hash
from scrbench.methods.profiles import get_profile
from scrbench.methods.registry import METHODS, create_method

VERSION = "0.3.0"

PINNED = {
    'ace/paper': '72a03a28c432806d',
    'ace/cpu': '25ed3fb8f3ca45e2',
    'ace/quick': 'db8964f07f189de2',
    'ace-quad/paper': '9f83eaa9ef308da2',
    'ace-quad/cpu': '64c26290296b7ac2',
    'ace-quad/quick': '7b550c074367002b',
    'egfs/paper': '92a7d715168bb069',
    'egfs/cpu': '1181b360dbde32d6',
    'egfs/quick': '5d256eba90292cd3',
    'egfs-dual/paper': '4c93691c331d63b7',
    'egfs-dual/cpu': 'b4101c537fd9b282',
    'egfs-dual/quick': '1495804afd2db65d',
    'egfs-mask-noconf/paper': 'c7836385a0e001cb',
    'egfs-mask-noconf/cpu': '4933b9326355521c',
    'egfs-mask-noconf/quick': 'f7478b4f39c19578',
    'egfs-nomask-conf/paper': '05f69404b109563d',
    'egfs-nomask-conf/cpu': '5b53f180bcedeb1d',
    'egfs-nomask-conf/quick': '01d37c8d9aea0841',
    'egfs-nomask-noconf/paper': '3a92205895fd5e58',
    'egfs-nomask-noconf/cpu': '93b51164126f5694',
    'egfs-nomask-noconf/quick': 'e7ec80151decbef9',
    'egfs-tau15/paper': '724ddab14f8e2b74',
    'egfs-tau15/cpu': 'cb1b1f94db12afcf',
    'egfs-tau15/quick': 'b68f485a1432be04',
    'egfs-tau20/paper': 'b6fb9763c8fc52ad',
    'egfs-tau20/cpu': '78d2f2209883f864',
    'egfs-tau20/quick': 'b06fb29c901d67f3',
    'egfs-tau5/paper': '40e247433be02c6a',
    'egfs-tau5/cpu': '4def4e1b52284876',
    'egfs-tau5/quick': '8c641dfa1bef377b',
    'quantile-conf-q0.3/paper': '11d5eef9f5b8640e',
    'quantile-conf-q0.3/cpu': '7dde8d76fdc56303',
    'quantile-conf-q0.3/quick': '1e38ee8a3e04afa1',
    'quantile-conf-q0.4/paper': '11aec36cbe1073c2',
    'quantile-conf-q0.4/cpu': '21fb23cc58ab3ffc',
    'quantile-conf-q0.4/quick': 'a697aa181ea76c2a',
    'quantile-conf-q0.5/paper': 'b1dd9a9cf846b044',
    'quantile-conf-q0.5/cpu': 'fe8e817e1ef61229',
    'quantile-conf-q0.5/quick': '5021c8f7b89eb348',
    'quantile-conf-q0.6/paper': 'cfc8b4bb91878222',
    'quantile-conf-q0.6/cpu': '7361231cfeace178',
    'quantile-conf-q0.6/quick': 'c93cd8470dfe91d8',
    'quantile-conf-q0.7/paper': '13bedbca88bc05c7',
    'quantile-conf-q0.7/cpu': '732b585c64c0cf12',
    'quantile-conf-q0.7/quick': '83c33ce44ed31b7d',
    'quantile-q0.3/paper': '1ba87b4a21d6bece',
    'quantile-q0.3/cpu': '47295ba378b9d3d4',
    'quantile-q0.3/quick': '161579718365e72c',
    'quantile-q0.4/paper': '732508c36c1bd1b6',
    'quantile-q0.4/cpu': '69659d07e8e023b5',
    'quantile-q0.4/quick': '7b4dbad148cddb00',
    'quantile-q0.5/paper': 'eabc0f90da167582',
    'quantile-q0.5/cpu': 'a740ebd2e36a31d0',
    'quantile-q0.5/quick': '82eb61774aa51040',
    'quantile-q0.6/paper': '1a22f314fa2a8343',
    'quantile-q0.6/cpu': 'ce63f4e448d11e64',
    'quantile-q0.6/quick': '22fdda0088fe63a6',
    'quantile-q0.7/paper': 'dc8d2cb2f317eaad',
    'quantile-q0.7/cpu': 'c6f164a25472986c',
    'quantile-q0.7/quick': 'fec1131fb05a2736',
    # the training-free reference rows (methods/reference.py): one identity under every profile
    'retrieval/paper': '5fc31ccdfa473f32',
    'retrieval/cpu': '5fc31ccdfa473f32',
    'retrieval/quick': '5fc31ccdfa473f32',
    'nearest-camera/paper': '0971a7730d63ee89',
    'nearest-camera/cpu': '0971a7730d63ee89',
    'nearest-camera/quick': '0971a7730d63ee89',
}

#: "<method>/<profile>:<overrides>" (flat field names, as suites and docs write them)
PINNED_OVERRIDES = {
    'ace/cpu:epochs=7': 'fc49a1e2b737d13c',
    'egfs/cpu:epochs=7': '64e8858fd7bcd70b',
    'quantile-q0.5/cpu:epochs=7': 'fb6462148f97b068',
    'ace/cpu:egfs_epochs=30': '25ed3fb8f3ca45e2',
    'egfs/cpu:egfs_epochs=30': '46d3da3869888970',
    'quantile-q0.5/cpu:egfs_epochs=30': '4f9f75eb98082805',
    'ace/cpu:egfs_prompt_fraction=0.2': '25ed3fb8f3ca45e2',
    'egfs/cpu:egfs_prompt_fraction=0.2': '19e71c88f530634b',
    'quantile-q0.5/cpu:egfs_prompt_fraction=0.2': '651ea9f57b6c5f98',
    'ace/cpu:mask_expander=points': '25ed3fb8f3ca45e2',
    'egfs/cpu:mask_expander=points': '7298795a3ca2258d',
    'quantile-q0.5/cpu:mask_expander=points': 'a740ebd2e36a31d0',
    'ace/quick:backbone=xfeat,egfs_alpha=5': 'db8964f07f189de2',
    'egfs/quick:backbone=xfeat,egfs_alpha=5': 'a7fa003bca10d16d',
    'quantile-q0.5/quick:backbone=xfeat,egfs_alpha=5': '13e99537815c0662',
}

CASES = {"cpu:epochs=7": {"epochs": 7}, "cpu:egfs_epochs=30": {"egfs_epochs": 30},
         "cpu:egfs_prompt_fraction=0.2": {"egfs_prompt_fraction": 0.2},
         "cpu:mask_expander=points": {"mask_expander": "points"},
         "quick:backbone=xfeat,egfs_alpha=5": {"backbone": "xfeat", "egfs_alpha": 5.0}}

PINNED_PROVENANCE = {
    "egfs/cpu:epochs=7": {
        "profile": "cpu",
        "backbone": "xfeat",
        "expander": "segments",
        "pose_solver": "opencv",
        "overridden": [],
        "profile_overrides": [
            "epochs"
        ],
        "pixel_scale": 0.7666666666666667
    },
    "egfs/cpu:egfs_epochs=30": {
        "profile": "cpu",
        "backbone": "xfeat",
        "expander": "segments",
        "pose_solver": "opencv",
        "overridden": [],
        "profile_overrides": [
            "egfs_epochs"
        ],
        "pixel_scale": 0.7666666666666667
    },
    "egfs/cpu:egfs_prompt_fraction=0.2": {
        "profile": "cpu",
        "backbone": "xfeat",
        "expander": "segments",
        "pose_solver": "opencv",
        "overridden": [],
        "profile_overrides": [
            "egfs_prompt_fraction"
        ],
        "pixel_scale": 0.7666666666666667
    },
    "egfs/cpu:mask_expander=points": {
        "profile": "cpu",
        "backbone": "xfeat",
        "expander": "points",
        "pose_solver": "opencv",
        "overridden": [
            "expander"
        ],
        "profile_overrides": [
            "mask_expander"
        ],
        "pixel_scale": 0.7666666666666667
    },
    "egfs/quick:backbone=xfeat,egfs_alpha=5": {
        "profile": "quick",
        "backbone": "xfeat",
        "expander": "segments",
        "pose_solver": "opencv",
        "overridden": [
            "backbone"
        ],
        "profile_overrides": [
            "backbone",
            "egfs_alpha"
        ],
        "pixel_scale": 0.5
    }
}


@pytest.fixture(autouse=True)
def _no_model_files(monkeypatch):
    """The hashes are those of a machine without the ACE encoder or SAM files (``auto`` is xfeat)."""
    for name in ("SCRBENCH_ACE_ENCODER", "SCRBENCH_SAM_ENCODER", "SCRBENCH_SAM_DECODER"):
        monkeypatch.delenv(name, raising=False)


def test_every_builtin_method_is_pinned():
    builtin = sorted(n for n in METHODS.names() if METHODS.origin(n) == "builtin")
    assert sorted({key.split("/")[0] for key in PINNED}) == builtin


@pytest.mark.parametrize("key", sorted(PINNED))
def test_builtin_hash_is_unchanged(key):
    name, profile = key.split("/")
    method = create_method(name, profile)
    assert config_hash(method.identity(), version=VERSION) == PINNED[key]
    assert method.config_hash == config_hash(method.identity())


@pytest.mark.parametrize("key", sorted(PINNED_OVERRIDES))
def test_overridden_hash_is_unchanged(key):
    name, case = key.split("/")
    profile = get_profile(case.split(":")[0]).override(**CASES[case])
    assert config_hash(create_method(name, profile).identity(), version=VERSION) == PINNED_OVERRIDES[key]


@pytest.mark.parametrize("key", sorted(PINNED_PROVENANCE))
def test_overridden_provenance_is_unchanged(key):
    name, case = key.split("/")
    profile = get_profile(case.split(":")[0]).override(**CASES[case])
    assert create_method(name, profile).provenance() == PINNED_PROVENANCE[key]
