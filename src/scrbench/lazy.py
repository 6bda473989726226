"""Names a package exports but imports on first use (a module ``__getattr__``, PEP 562).

Why: ``scrbench methods`` and ``scrbench suites`` import ``scrbench``, ``scrbench.methods.ace`` and
``scrbench.methods.egfs`` to list names and read profiles, and must not pay for PyTorch and OpenCV
(seconds) to do it. Each of those packages hands its table of lazy names to ``lazy_exports`` instead
of carrying its own copy of the hook.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from importlib import import_module
from typing import Any


def lazy_exports(package: str, table: Mapping[str, str]) -> Callable[[str], Any]:
    """The ``__getattr__`` of ``package``: ``name`` is read from the module ``table[name]`` on first use
    and kept in the package, so the hook runs once per name."""

    def __getattr__(name: str) -> Any:
        module = table.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(import_module(module), name)
        setattr(sys.modules[package], name, value)
        return value

    return __getattr__
