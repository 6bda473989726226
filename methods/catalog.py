"""The one registry of method factories (``METHODS``), apart from the functions that use it
(``methods.registry``) so that the profiles can load it without an import cycle: loading it
imports the built-in families and the plugins, whose modules declare their profile fields
(``methods.profiles.declare_fields``)."""

from __future__ import annotations

from collections.abc import Callable

from scrbench.registry import Registry

MethodFactory = Callable[..., object]

METHODS: Registry[MethodFactory] = Registry(
    "method", builtins=("scrbench.methods.ace", "scrbench.methods.egfs"), entry_points="scrbench.methods")
