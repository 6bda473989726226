"""EGFS, EGFS dual, quantile-threshold baselines and ablation variants: ``EgfsConfig``s of one
``EgfsMethod`` class (``egfs-dual`` wraps it in the shared ``EnsembleMethod``).

=======================  ========================================================================
name                     configuration (everything else as ``egfs``)
=======================  ========================================================================
egfs                     error-guided masks (the profile's ``mask_expander``: ``sam-onnx`` at
                         ``paper``, ``segments`` at ``cpu`` / ``quick``; tau = 10 %) + confidence
                         head, median-confidence mask refinement and inference filtering
egfs-dual                two ``egfs`` heads over camera clusters (as ACE's ensembles)
quantile-q0.3 .. 0.7     ACE trained in EGFS's rounds on the mask r < Q_q(R) per image: no
                         expander, no confidence head, refinement or inference filtering
quantile-conf-q0.3 ..    EGFS with only the mask source replaced by r < Q_q(R): keeps the
                         confidence head and loss, the refinement and the inference filtering
egfs-nomask-noconf       ACE's head and loss in EGFS's rounds, whole images refilled every round
egfs-mask-noconf         masks without refinement, ACE's head and loss, no inference filtering
egfs-nomask-conf         confidence head, loss and inference filtering; whole images every round

The four ablation rows share EGFS's epochs, rounds and one buffer refill per round (fresh
augmentations, masked or not), so each pair of rows differs in masks or confidence only.
egfs-tau5/15/20          prompt proportion tau = 5 / 15 / 20 %
=======================  ========================================================================

The expander is profile data, not a method name: ``sam-onnx`` reads its ONNX files from
``SCRBENCH_SAM_ENCODER`` / ``SCRBENCH_SAM_DECODER``; their content hash joins the configuration,
their paths do not (docs/methods.md).

Importing this package registers the names and declares EGFS's profile fields, and loads nothing
else (``scrbench methods`` and ``suites`` import it): the method's code (PyTorch, OpenCV) loads when a
method is built, or when ``EgfsConfig`` / ``EgfsMethod`` is first read from here.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from scrbench.defaults import SAM_DECODER_ENV, SAM_ENCODER_ENV
from scrbench.fingerprints import files_fingerprint
from scrbench.lazy import lazy_exports
from scrbench.methods.catalog import QUANTILES
from scrbench.methods.egfs.config import FAMILY  # declares EGFS's profile fields
from scrbench.methods.profiles import Profile, get_profile
from scrbench.methods.registry import register_method

if TYPE_CHECKING:
    from scrbench.methods.base import Method
    from scrbench.methods.egfs.method import EgfsConfig, EgfsMethod

_LAZY = {"EgfsConfig": "scrbench.methods.egfs.method", "EgfsMethod": "scrbench.methods.egfs.method"}


__getattr__ = lazy_exports(__name__, _LAZY)


TAUS = (0.05, 0.15, 0.20)

#: name -> EgfsConfig fields (on top of the defaults and the profile); ``n_heads`` makes an ensemble.
VARIANTS: dict[str, dict[str, Any]] = {
    "egfs": {},
    "egfs-dual": {"n_heads": 2},
    **{f"quantile-q{q}": {"mask_source": "quantile", "quantile": q, "confidence": False} for q in QUANTILES},
    **{f"quantile-conf-q{q}": {"mask_source": "quantile", "quantile": q} for q in QUANTILES},
    "egfs-mask-noconf": {"masks": True, "confidence": False},
    "egfs-nomask-conf": {"masks": False, "confidence": True},
    "egfs-nomask-noconf": {"masks": False, "confidence": False},
    **{f"egfs-tau{round(t * 100)}": {"prompt_fraction": t} for t in TAUS},
}


def sam_files_from_env() -> tuple[Path, Path] | None:
    """The SAM encoder and decoder ONNX files named by the environment, or None when either is unset."""
    encoder, decoder = os.environ.get(SAM_ENCODER_ENV), os.environ.get(SAM_DECODER_ENV)
    if not encoder or not decoder:
        return None
    return Path(encoder).expanduser().resolve(), Path(decoder).expanduser().resolve()


def _resolve_expander(profile: Profile, fields: dict[str, Any]) -> dict[str, Any]:
    """The expander fields of an EGFS configuration: the profile's ``mask_expander`` unless the caller
    names one; for ``sam-onnx`` the model files (options, else the environment) and their content
    fingerprint. Missing files are not an error here but in ``EgfsMethod.check`` (while planning)."""
    # lazy: the expanders load OpenCV and onnxruntime; registering the names needs neither
    from scrbench.methods.egfs.expanders.sam_onnx import PROMPT_MODES as SAM_PROMPT_MODES

    fields.setdefault("expander", profile.of(FAMILY).expander)
    options = dict(fields.get("expander_options") or ())
    if fields["expander"] == "sam-onnx":
        # how the prompts become one mask is named in the configuration (so in its hash) even when
        # it is the default: a default that changes must not pass for an earlier run's choice
        options.setdefault("prompts", SAM_PROMPT_MODES[0])
    if fields["expander"] == "sam-onnx" and not fields.get("expander_fingerprint"):
        if "encoder" not in options or "decoder" not in options:
            env = sam_files_from_env()
            if env is not None:
                options.setdefault("encoder", str(env[0]))
                options.setdefault("decoder", str(env[1]))
        files = [Path(options[k]) for k in ("encoder", "decoder") if k in options]
        if len(files) == 2 and all(f.is_file() for f in files):
            fields["expander_fingerprint"] = files_fingerprint(files)
    fields["expander_options"] = tuple(sorted(options.items()))
    return fields


def create_egfs(profile: str | Profile = "cpu", device: str | None = None, name: str = "egfs",
                n_heads: int = 1, **fields: Any) -> Method:
    """An EGFS method (one head), or an ensemble of ``n_heads`` EGFS heads over camera clusters."""
    # lazy: loads torch ~6 s, cv2 ~0.4 s (cold); listing the methods needs neither
    from scrbench.methods.common.scr_method import build, make_config
    from scrbench.methods.egfs.method import EgfsConfig, EgfsMethod

    profile = get_profile(profile)
    fields = _resolve_expander(profile, dict(fields))
    return build(EgfsMethod, name, make_config(EgfsConfig, profile, **fields), device, n_heads)


def _factory(name: str, fields: dict[str, Any]):
    def factory(profile: Profile, device: str | None = None) -> Method:
        return create_egfs(profile, device, name=name, **fields)

    factory.__name__ = f"create_{name.replace('-', '_').replace('.', '_')}"
    return factory


for _name, _fields in VARIANTS.items():
    register_method(_name, _factory(_name, _fields))

__all__ = ["VARIANTS", "EgfsConfig", "EgfsMethod", "create_egfs", "sam_files_from_env"]
