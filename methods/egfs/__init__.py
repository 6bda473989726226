"""EGFS, EGFS dual, quantile-threshold baselines and ablation variants: all ``EgfsConfig``s of one
``EgfsMethod`` class (``egfs-dual`` wraps it in the shared ``EnsembleMethod``).

=====================  ==========================================================================
name                   configuration (everything else as ``egfs``)
=====================  ==========================================================================
egfs                   error-guided masks (segments expander, tau = 10 %) + confidence head,
                       median-confidence mask refinement and inference filtering
egfs-dual              two ``egfs`` heads over camera clusters (as ACE's ensembles)
quantile-q0.3 .. 0.7   mask = r < Q_q(R) per image instead of the expanded mask; keeps the rounds,
                       the confidence head and loss, the refinement and the inference filtering
egfs-nomask-noconf     no masks, no confidence: ACE's head and loss for EGFS's epochs
egfs-mask-noconf       masks without refinement, ACE's head and loss, no inference filtering
egfs-nomask-conf       confidence head, loss and inference filtering; whole images every round
egfs-tau5/15/20        prompt proportion tau = 5 / 15 / 20 %
=====================  ==========================================================================
"""

from __future__ import annotations

import dataclasses
from typing import Any

from methods.base import Method
from methods.common.ensemble import EnsembleMethod
from methods.egfs.method import EgfsConfig, EgfsMethod, make_config
from methods.profiles import Profile
from methods.registry import register_method

QUANTILES = (0.3, 0.4, 0.5, 0.6, 0.7)
TAUS = (0.05, 0.15, 0.20)

#: name -> EgfsConfig fields (on top of the defaults and the profile).
VARIANTS: dict[str, dict[str, Any]] = {
    "egfs": {},
    "egfs-dual": {"n_heads": 2},
    **{f"quantile-q{q}": {"mask_source": "quantile", "quantile": q} for q in QUANTILES},
    "egfs-nomask-noconf": {"masks": False, "confidence": False},
    "egfs-mask-noconf": {"masks": True, "confidence": False},
    "egfs-nomask-conf": {"masks": False, "confidence": True},
    **{f"egfs-tau{round(t * 100)}": {"prompt_fraction": t} for t in TAUS},
}


def create_egfs(profile: str | Profile = "cpu", device: str | None = None, name: str = "egfs",
                **fields: Any) -> Method:
    """An EGFS method (one head), or an ensemble of ``n_heads`` EGFS heads over camera clusters."""
    config = make_config(profile, device, **fields)
    if config.n_heads == 1:
        return EgfsMethod(name, config)
    member = EgfsMethod("egfs", dataclasses.replace(config, n_heads=1))  # one backbone for all heads
    return EnsembleMethod(name, config, lambda: member, config.n_heads, seed=config.seed)


def _factory(name: str, fields: dict[str, Any]):
    def factory(profile: Profile, device: str | None = None) -> Method:
        return create_egfs(profile, device, name=name, **fields)

    factory.__name__ = f"create_{name.replace('-', '_').replace('.', '_')}"
    return factory


for _name, _fields in VARIANTS.items():
    register_method(_name, _factory(_name, _fields))

__all__ = ["VARIANTS", "EgfsConfig", "EgfsMethod", "create_egfs", "make_config"]
