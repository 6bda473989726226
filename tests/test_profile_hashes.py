"""Configuration hashes of every built-in method under each built-in profile, pinned.

The hash keys cached results (``runner._cache_lookup``) and stored model folders, so a refactor of
where configuration fields live (the common profile, a method family's own fields) must not move a
single one: these values were computed on the code before method-owned configuration existed. The
harness version is fixed here (the real hash also covers ``__version__``, which changes on purpose
with a release); what is pinned is the identity a method hashes. Also pinned: overrides by their
flat names (a suite's ``[profile_overrides]``) and the provenance they record.

A deliberate change of a method's configuration updates its pins in the same commit, saying why:
``egfs-nomask-noconf`` became EGFS's schedule without masks and confidence (commit 9e34880, no
longer ACE itself), so its three pins are those of that change.
"""

from __future__ import annotations

import pytest

from scrbench.methods.base import config_hash
from scrbench.methods.profiles import get_profile
from scrbench.methods.registry import METHODS, create_method

VERSION = "0.3.0"

PINNED = {
    'ace/paper': '72a03a28c432806d',
    'ace/cpu': '032c64669cb7b7ce',
    'ace/quick': 'ae09a10f91ee5cce',
    'ace-quad/paper': '9f83eaa9ef308da2',
    'ace-quad/cpu': '47d3320e11258963',
    'ace-quad/quick': 'bf4d0998c781b43e',
    'egfs/paper': 'dab2245e48e2b3e7',
    'egfs/cpu': '365332e11cca6d2e',
    'egfs/quick': 'cdf2a4d73f92f462',
    'egfs-dual/paper': '131f5abf63afa86c',
    'egfs-dual/cpu': '8587de568f257c67',
    'egfs-dual/quick': '4954db3d82e5cd15',
    'egfs-mask-noconf/paper': 'c7f6c97f9b5c4c23',
    'egfs-mask-noconf/cpu': '1f24bbde0e66798f',
    'egfs-mask-noconf/quick': '87b4410f969673c2',
    'egfs-nomask-conf/paper': '05f69404b109563d',
    'egfs-nomask-conf/cpu': '2d3343127bde33e1',
    'egfs-nomask-conf/quick': '455a7fc2f0e81dd8',
    'egfs-nomask-noconf/paper': '3a92205895fd5e58',
    'egfs-nomask-noconf/cpu': 'da2b2a5ca17a3ecc',
    'egfs-nomask-noconf/quick': '6867a0ce156a2769',
    'egfs-tau15/paper': '17dcc966407fdaf2',
    'egfs-tau15/cpu': 'f3070c629d74bf3f',
    'egfs-tau15/quick': '3a4b8951b6d6d69f',
    'egfs-tau20/paper': '9c228367b73472b5',
    'egfs-tau20/cpu': '6f528654f73d5117',
    'egfs-tau20/quick': 'd00282ef5c758cec',
    'egfs-tau5/paper': '04fcd9cbe18cd501',
    'egfs-tau5/cpu': '957fb5adf72d5d29',
    'egfs-tau5/quick': 'd037a7e8c6060b06',
    'quantile-conf-q0.3/paper': '11d5eef9f5b8640e',
    'quantile-conf-q0.3/cpu': 'd916d4a21507bd39',
    'quantile-conf-q0.3/quick': '9bcf33de962fc49c',
    'quantile-conf-q0.4/paper': '11aec36cbe1073c2',
    'quantile-conf-q0.4/cpu': '35dc7fbed3836505',
    'quantile-conf-q0.4/quick': 'e66b694c99167883',
    'quantile-conf-q0.5/paper': 'b1dd9a9cf846b044',
    'quantile-conf-q0.5/cpu': 'e0bf55cd19182396',
    'quantile-conf-q0.5/quick': '7897acdb174c2702',
    'quantile-conf-q0.6/paper': 'cfc8b4bb91878222',
    'quantile-conf-q0.6/cpu': '3614e8ab79ceaf61',
    'quantile-conf-q0.6/quick': '1c4a161da03e263a',
    'quantile-conf-q0.7/paper': '13bedbca88bc05c7',
    'quantile-conf-q0.7/cpu': 'c8c7210fa2e61982',
    'quantile-conf-q0.7/quick': '0ce4b0b95554a213',
    'quantile-q0.3/paper': '1ba87b4a21d6bece',
    'quantile-q0.3/cpu': '918a62bef8ac91a2',
    'quantile-q0.3/quick': '6bf02cdf3f3424ca',
    'quantile-q0.4/paper': '732508c36c1bd1b6',
    'quantile-q0.4/cpu': '2e6e1cd670cba322',
    'quantile-q0.4/quick': 'f9fb94769a0c74c2',
    'quantile-q0.5/paper': 'eabc0f90da167582',
    'quantile-q0.5/cpu': '6cdfebab7345c45f',
    'quantile-q0.5/quick': '9b23fe27ce7cc5ea',
    'quantile-q0.6/paper': '1a22f314fa2a8343',
    'quantile-q0.6/cpu': '861f869d8ebc27c6',
    'quantile-q0.6/quick': 'c8978f9b2b496605',
    'quantile-q0.7/paper': 'dc8d2cb2f317eaad',
    'quantile-q0.7/cpu': '65c97a226ab119bf',
    'quantile-q0.7/quick': '17c18c3480ded82e',
}

#: "<method>/<profile>:<overrides>" (flat field names, as suites and docs write them)
PINNED_OVERRIDES = {
    'ace/cpu:epochs=7': '83d3022d8be8c29e',
    'egfs/cpu:epochs=7': 'a3a3601fca89d7b7',
    'quantile-q0.5/cpu:epochs=7': '71d3c01f87c7ba25',
    'ace/cpu:egfs_epochs=30': '032c64669cb7b7ce',
    'egfs/cpu:egfs_epochs=30': '7684b0535ec0bff7',
    'quantile-q0.5/cpu:egfs_epochs=30': '07a60b1d03e76da4',
    'ace/cpu:egfs_prompt_fraction=0.2': '032c64669cb7b7ce',
    'egfs/cpu:egfs_prompt_fraction=0.2': 'd10849f695a766ac',
    'quantile-q0.5/cpu:egfs_prompt_fraction=0.2': 'ccba36131c9439a3',
    'ace/cpu:mask_expander=points': '032c64669cb7b7ce',
    'egfs/cpu:mask_expander=points': 'ae1f3aa4d2204180',
    'quantile-q0.5/cpu:mask_expander=points': '6cdfebab7345c45f',
    'ace/quick:backbone=xfeat,egfs_alpha=5': 'ae09a10f91ee5cce',
    'egfs/quick:backbone=xfeat,egfs_alpha=5': 'b8722797a0094b48',
    'quantile-q0.5/quick:backbone=xfeat,egfs_alpha=5': 'a8bc34ef5935be35',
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
        ]
    },
    "egfs/cpu:egfs_epochs=30": {
        "profile": "cpu",
        "backbone": "xfeat",
        "expander": "segments",
        "pose_solver": "opencv",
        "overridden": [],
        "profile_overrides": [
            "egfs_epochs"
        ]
    },
    "egfs/cpu:egfs_prompt_fraction=0.2": {
        "profile": "cpu",
        "backbone": "xfeat",
        "expander": "segments",
        "pose_solver": "opencv",
        "overridden": [],
        "profile_overrides": [
            "egfs_prompt_fraction"
        ]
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
        ]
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
        ]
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
