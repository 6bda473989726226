"""The built-in methods by name, without their code: which family each belongs to and which module
registers it.

Why a catalog: the commands that only read the results store (``tables``, ``report``, ``runs``, ...)
need method *names* (a table's rows, the error-mask table's quantiles) and families, and importing
a method's module loads PyTorch (seconds). The registry (``methods.registry.METHODS``) reads this
catalog to answer names and import only the module of the method it is asked to build; a test
checks that importing the modules registers exactly these names. Plugins are named by their
entry-point metadata, which needs no import either. Standard library only: keep it so.
"""

from __future__ import annotations

from typing import NamedTuple

#: q of the quantile-threshold baselines (mask r < Q_q(R)), the error-mask table's columns.
QUANTILES = (0.3, 0.4, 0.5, 0.6, 0.7)
#: Prompt proportions tau of the prompt-proportion table besides EGFS's default 10 % (in percent).
TAU_PERCENTS = (5, 15, 20)

ACE_MODULE = "scrbench.methods.ace"
EGFS_MODULE = "scrbench.methods.egfs"
REFERENCE_MODULE = "scrbench.methods.reference"
#: The family of the reference rows (``methods.reference``): training-free answers that say what a
#: score is worth. Tables and the report mark their rows and never rank them; read it from a run's
#: ``family`` (stored with every run) or from ``is_reference`` for a built-in name.
REFERENCE_FAMILY = "reference"
#: The entry-point group of method plugins (a plugin's module may declare profile fields too).
ENTRY_POINT_GROUP = "scrbench.methods"


class BuiltinMethod(NamedTuple):
    """A built-in method's family (``Method.family`` of what its factory builds) and its module."""

    family: str
    module: str


#: name -> family and registering module, in the registry's order.
BUILTIN_METHODS: dict[str, BuiltinMethod] = {
    "ace": BuiltinMethod("ace", ACE_MODULE),
    "ace-quad": BuiltinMethod("ensemble", ACE_MODULE),
    "egfs": BuiltinMethod("egfs", EGFS_MODULE),
    "egfs-dual": BuiltinMethod("ensemble", EGFS_MODULE),
    **{f"quantile-q{q}": BuiltinMethod("egfs", EGFS_MODULE) for q in QUANTILES},
    **{f"quantile-conf-q{q}": BuiltinMethod("egfs", EGFS_MODULE) for q in QUANTILES},
    "egfs-mask-noconf": BuiltinMethod("egfs", EGFS_MODULE),
    "egfs-nomask-conf": BuiltinMethod("egfs", EGFS_MODULE),
    "egfs-nomask-noconf": BuiltinMethod("egfs", EGFS_MODULE),
    **{f"egfs-tau{t}": BuiltinMethod("egfs", EGFS_MODULE) for t in TAU_PERCENTS},
    "retrieval": BuiltinMethod(REFERENCE_FAMILY, REFERENCE_MODULE),
    "nearest-camera": BuiltinMethod(REFERENCE_FAMILY, REFERENCE_MODULE),
}

#: The built-in reference methods, in the order their rows are printed.
REFERENCE_METHODS = tuple(name for name, entry in BUILTIN_METHODS.items() if entry.family == REFERENCE_FAMILY)


def is_reference(method: str, family: str | None = None) -> bool:
    """Whether a run of ``method`` (recorded with ``family``, when known) is a reference row: its
    family says so, or it is a built-in reference name."""
    return family == REFERENCE_FAMILY or (family in (None, "") and method in REFERENCE_METHODS)


def builtin_modules() -> dict[str, str]:
    """name -> the module whose import registers it (what ``Registry(lazy=...)`` takes)."""
    return {name: entry.module for name, entry in BUILTIN_METHODS.items()}
