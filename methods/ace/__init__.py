"""ACE and ACE ensembles (registered as ``ace`` and ``ace-quad``: four heads over camera clusters).

Importing this package registers the two names and declares ACE's profile fields (``config``), and
loads nothing else: ``scrbench methods`` and ``scrbench suites`` import it to list names and read
profiles, and the method's code (PyTorch, OpenCV: seconds) loads when a method is built, or when
``AceConfig`` / ``AceMethod`` is first read from here.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from scrbench.lazy import lazy_exports
from scrbench.methods.ace import config as config  # declares ACE's profile fields
from scrbench.methods.registry import register_method

if TYPE_CHECKING:
    from scrbench.methods.ace.method import AceConfig, AceMethod
    from scrbench.methods.base import Method
    from scrbench.methods.profiles import Profile

_LAZY = {"AceConfig": "scrbench.methods.ace.method", "AceMethod": "scrbench.methods.ace.method"}


__getattr__ = lazy_exports(__name__, _LAZY)


def create_ace(profile: str | Profile = "cpu", device: str | None = None, n_heads: int = 1,
               name: str | None = None, **fields) -> Method:
    """ACE with one head, or an ensemble of ``n_heads`` ACE heads over camera clusters."""
    # lazy: loads torch ~6 s, cv2 ~0.4 s (cold); listing the methods needs neither
    from scrbench.methods.ace.method import AceConfig, AceMethod
    from scrbench.methods.common.scr_method import create_scr_method

    name = name or ("ace" if n_heads == 1 else f"ace-x{n_heads}")
    return create_scr_method(AceMethod, AceConfig, name, profile, device, n_heads, **fields)


def _ace(profile: Profile, device: str | None = None) -> Method:
    return create_ace(profile, device, name="ace")


def _ace_quad(profile: Profile, device: str | None = None) -> Method:
    return create_ace(profile, device, n_heads=4, name="ace-quad")


register_method("ace", _ace)
register_method("ace-quad", _ace_quad)

__all__ = ["AceConfig", "AceMethod", "create_ace"]
