"""scrbench: a benchmark harness for scene coordinate regression (SCR) visual localization.

The public API for users and plugin authors lives here; everything else is reached through the
three layers ``scrbench.datasets`` (scenes and readers), ``scrbench.methods`` (SCR methods behind
one interface) and ``scrbench.benchmark`` (runner, scoring, store, tables, command line).

    from scrbench import Estimate, Method, Model, create_method, register_method

A new SCR method reuses the shared core (``AceMethod``, ``AceConfig``, ``HeadTrainer``,
``create_scr_method``) and declares its own profile fields (``ProfileField``, ``declare_fields``):
the README's plugin example does both.

Names are imported on first use, so ``import scrbench.datasets`` does not load the methods (nor
torch) and the layers can import the foundations of this package (errors, registry, defaults)
without an import cycle.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from scrbench.errors import DataError, ScrbenchError
from scrbench.lazy import lazy_exports
from scrbench.version import __version__

if TYPE_CHECKING:
    from scrbench.methods.ace import AceConfig, AceMethod
    from scrbench.methods.base import Estimate, Method, Model
    from scrbench.methods.common.scr_method import create_scr_method
    from scrbench.methods.common.trainer import HeadTrainer
    from scrbench.methods.profiles import Profile, ProfileField, declare_fields, get_profile
    from scrbench.methods.regime import RegimeFigures, TrainingBudget
    from scrbench.methods.registry import available_methods, create_method, register_method

_LAZY = {
    "AceConfig": "scrbench.methods.ace",
    "AceMethod": "scrbench.methods.ace",
    "HeadTrainer": "scrbench.methods.common.trainer",
    "Profile": "scrbench.methods.profiles",
    "ProfileField": "scrbench.methods.profiles",
    "create_scr_method": "scrbench.methods.common.scr_method",
    "declare_fields": "scrbench.methods.profiles",
    "get_profile": "scrbench.methods.profiles",
    "Estimate": "scrbench.methods.base",
    "Method": "scrbench.methods.base",
    "Model": "scrbench.methods.base",
    "RegimeFigures": "scrbench.methods.regime",
    "TrainingBudget": "scrbench.methods.regime",
    "available_methods": "scrbench.methods.registry",
    "create_method": "scrbench.methods.registry",
    "register_method": "scrbench.methods.registry",
}

__all__ = ["AceConfig", "AceMethod", "DataError", "Estimate", "HeadTrainer", "Method", "Model", "Profile",
           "ProfileField", "RegimeFigures", "ScrbenchError", "TrainingBudget", "__version__", "available_methods",
           "create_method", "create_scr_method", "declare_fields", "get_profile", "register_method"]


def __dir__() -> list[str]:
    """The public API is listed before it is imported (``dir(scrbench)`` shows ``Method``)."""
    return sorted(set(globals()) | set(__all__))


__getattr__ = lazy_exports(__name__, _LAZY)
