"""The one registration mechanism: a small typed registry of named things of one kind.

Methods, backbones, mask expanders, recall thresholds, table rows, compare rules and bench steps are
each a ``Registry``. Built-in entries register themselves when their module is imported (the
registry imports ``builtins`` on first use); packages outside this repository add entries through
an entry-point group (``scrbench.methods``, ``scrbench.backbones``, ``scrbench.expanders``).

Why one mechanism: every kind then answers the same questions the same way (what is known, where
it came from, the one-line error for an unknown name), and plugins are isolated in one place. A
plugin that fails to import (any exception, ``SystemExit`` included) is one warning line and is
unavailable (whatever it registered while importing is taken back); a plugin cannot take over a
built-in name; what it prints while importing goes to stderr, so ``--json`` output stays JSON; the
rest of the tool keeps working. (A plugin that kills its process, ``os._exit``, cannot be stopped
short of importing it in another process.)

Names must be usable as one path component (results are filed under them): letters, digits and
``. _ + -``, not starting with a dot, at most ``MAX_NAME`` characters.
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import re
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from importlib.metadata import EntryPoint, entry_points
from typing import Generic, TypeVar, overload

from scrbench.errors import ScrbenchError
from scrbench.names import SAFE_NAME, check_name

T = TypeVar("T")
BUILTIN = "builtin"
RUNTIME = "runtime"

log = logging.getLogger("scrbench")


def caller_origin(depth: int = 1) -> str:
    """``builtin`` when the code ``depth`` frames above the caller belongs to the scrbench package,
    else ``runtime``: how a registration tells built-in entries from a user's."""
    module = sys._getframe(depth + 1).f_globals.get("__name__", "")
    return BUILTIN if module == "scrbench" or module.startswith("scrbench.") else RUNTIME


class Registry(Generic[T]):
    """Named ``T``s in registration order, with their origin (``builtin``, ``runtime`` or
    ``plugin:<module>:<attr>``).

    ``builtins`` are modules imported on first use, whose import registers the built-in entries;
    ``lazy`` names built-in entries without importing anything (name -> the module that registers
    it): ``declared`` answers from it and the entry points' metadata, and ``get`` of such a name
    imports that one module only (store-reading commands ask for names; method code loads PyTorch);
    ``entry_points`` is the group whose entries (loaded after the built-ins) are plugins.
    ``validate(name, item)`` may raise ScrbenchError to refuse an entry (a plugin that fails it is
    skipped with a warning). ``names`` is the pattern names must match (by default: a safe path
    component, since results are filed under method names; kinds whose names never become paths,
    such as compare rules keyed by a column pattern, may allow more).
    """

    def __init__(self, kind: str, *, builtins: Sequence[str] = (), entry_points: str | None = None,
                 validate: Callable[[str, T], None] | None = None, names: re.Pattern[str] = SAFE_NAME,
                 lazy: Mapping[str, str] | None = None):
        self.kind = kind
        self.lazy = dict(lazy or {})
        self.builtins = tuple(dict.fromkeys((*builtins, *self.lazy.values())))
        self.group = entry_points
        self.validate = validate
        self.names_pattern = names
        self._items: dict[str, T] = {}
        self._origin: dict[str, str] = {}
        self._loaded = False

    # -- registering -------------------------------------------------------------------------------
    @overload
    def register(self, name: str, item: T, *, origin: str | None = None) -> T: ...

    @overload
    def register(self, name: str, item: None = None, *, origin: str | None = None) -> Callable[[T], T]: ...

    def register(self, name: str, item: T | None = None, *, origin: str | None = None) -> T | Callable[[T], T]:
        """Add ``item`` under ``name`` (or use as a decorator). Entries registered by code of the
        ``scrbench`` package are built-in; others are ``runtime`` unless ``origin`` says.
        Registering the same object twice under one name is a no-op; another object under a taken
        name is an error (built-in names can never be taken over)."""
        origin = origin or caller_origin(1)
        if item is None:
            return lambda obj: self.register(name, obj, origin=origin)
        check_name(self.kind, name, self.names_pattern)
        if name in self._items:
            if self._items[name] is item or self._items[name] == item:
                return item
            raise ScrbenchError(f"{self.kind} {name!r} is already registered ({self._origin[name]}); "
                                f"{origin} cannot register it again")
        if self.validate is not None:
            self.validate(name, item)
        self._items[name] = item
        self._origin[name] = origin
        return item

    def unregister(self, name: str) -> None:
        """Remove a non-built-in entry (tests, and plugins that were refused)."""
        if self._origin.get(name) == BUILTIN:
            raise ScrbenchError(f"{self.kind} {name!r} is built in and cannot be removed")
        self._items.pop(name, None)
        self._origin.pop(name, None)

    # -- loading -----------------------------------------------------------------------------------
    def load(self) -> None:
        """Import the built-in modules, then the entry-point plugins (once)."""
        if self._loaded:
            return
        self._loaded = True  # first: a built-in module that reads the registry while loading must not recurse
        for module in self.builtins:
            importlib.import_module(module)
        if self.group:
            for ep in entry_points(group=self.group):
                self._load_plugin(ep)

    def _load_plugin(self, ep: EntryPoint) -> None:
        origin = f"plugin:{ep.value}"
        if ep.name in self._items:
            holder = self._origin[ep.name]
            if holder == origin:
                return
            log.warning("scrbench: ignoring %s plugin %s (%s): the name is taken (%s)", self.kind, ep.name,
                        ep.value, holder)
            return
        before = set(self._items)
        try:
            with contextlib.redirect_stdout(sys.stderr):
                item = ep.load()
            self.register(ep.name, item, origin=origin)
        except BaseException as exc:  # SystemExit at import included (KeyboardInterrupt re-raised)
            if isinstance(exc, KeyboardInterrupt):
                raise
            for name in set(self._items) - before:  # what the failed import registered is taken back
                if self._origin[name] != BUILTIN:
                    self._items.pop(name)
                    self._origin.pop(name)
            detail = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            log.warning("scrbench: %s plugin %s (%s) is unavailable: %s%s", self.kind, ep.name, ep.value,
                        type(exc).__name__, f": {detail}" if detail else "")

    def reset_plugins(self) -> None:
        """Forget plugins and runtime entries, so the next use loads the entry points again (tests
        install plugins at run time)."""
        for name in [n for n, o in self._origin.items() if o != BUILTIN]:
            self._items.pop(name)
            self._origin.pop(name)
        self._loaded = False

    def _load_lazy(self, name: str) -> None:
        """Import the module that ``lazy`` says registers ``name``; it must register it."""
        if name in self._items or name not in self.lazy:
            return
        importlib.import_module(self.lazy[name])
        if name not in self._items:
            raise ScrbenchError(f"{self.kind} {name!r}: its module {self.lazy[name]} did not register it")

    # -- reading -----------------------------------------------------------------------------------
    def declared(self) -> dict[str, str]:
        """name -> origin of every entry known without importing code: the ``lazy`` built-ins, what is
        registered already and the entry-point plugins by their metadata (``plugin:<module>:<attr>``;
        a plugin that fails to load still appears here: ``names`` loads and checks them)."""
        out = {name: BUILTIN for name in self.lazy}
        out.update(self._origin)
        if self.group:
            for ep in entry_points(group=self.group):
                out.setdefault(ep.name, f"plugin:{ep.value}")
        return out

    def get(self, name: str) -> T:
        if isinstance(name, str) and name in self.lazy:
            self._load_lazy(name)  # that module only: building `ace` never imports EGFS's code
        else:
            self.load()
        try:
            return self._items[name]
        except (KeyError, TypeError):
            raise ScrbenchError(f"unknown {self.kind} {name!r}; known: {', '.join(self._items)}") from None

    def origin(self, name: str) -> str:
        if isinstance(name, str) and name in self.lazy:
            return BUILTIN  # declared built in: no import needed to say so
        self.get(name)
        return self._origin[name]

    def names(self) -> list[str]:
        """The built-ins in the catalog's order (``lazy``), then the rest as registered: the order a
        listing shows does not depend on which module some earlier code happened to import first."""
        self.load()
        return [n for n in self.lazy if n in self._items] + [n for n in self._items if n not in self.lazy]

    def items(self) -> list[tuple[str, T]]:
        return [(name, self._items[name]) for name in self.names()]

    def origins(self) -> dict[str, str]:
        """name -> origin, sorted by name."""
        self.load()
        return dict(sorted(self._origin.items()))

    def __contains__(self, name: object) -> bool:
        self.load()
        return name in self._items

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        self.load()
        return len(self._items)

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, {len(self._items)} entries)"
