"""ACE and ACE ensembles (registered as ``ace`` and ``ace-quad``: four heads over camera clusters)."""

from __future__ import annotations

from scrbench.methods.ace.method import AceConfig, AceMethod
from scrbench.methods.base import Method
from scrbench.methods.common.scr_method import create_scr_method
from scrbench.methods.profiles import Profile
from scrbench.methods.registry import register_method


def create_ace(profile: str | Profile = "cpu", device: str | None = None, n_heads: int = 1,
               name: str | None = None, **fields) -> Method:
    """ACE with one head, or an ensemble of ``n_heads`` ACE heads over camera clusters."""
    name = name or ("ace" if n_heads == 1 else f"ace-x{n_heads}")
    return create_scr_method(AceMethod, AceConfig, name, profile, device, n_heads, **fields)


def _ace(profile: Profile, device: str | None = None) -> Method:
    return create_ace(profile, device, name="ace")


def _ace_quad(profile: Profile, device: str | None = None) -> Method:
    return create_ace(profile, device, n_heads=4, name="ace-quad")


register_method("ace", _ace)
register_method("ace-quad", _ace_quad)

__all__ = ["AceConfig", "AceMethod", "create_ace"]
