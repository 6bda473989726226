"""Named method configurations: the built-in ones and those of ``scrbench.methods`` entry points.

An entry is a factory ``factory(profile: Profile, device: str | None = None) -> Method``. Built-in
families register theirs when their module is imported; a package outside this repository exposes
a factory under the entry-point group ``scrbench.methods`` (the entry-point name is the method
name). A factory, ``check()`` or configuration (``config_hash``, ``describe()``) of a plugin that
raises anything but a ScrbenchError, ``SystemExit`` included, is reported as one line naming the
method, not a traceback (nor a silent exit).
"""

from __future__ import annotations

from collections.abc import Callable

from scrbench.errors import ScrbenchError
from scrbench.methods.base import Method
from scrbench.methods.catalog import BUILTIN_METHODS, ENTRY_POINT_GROUP, builtin_modules
from scrbench.methods.profiles import Profile, get_profile
from scrbench.registry import BUILTIN, Registry, caller_origin

MethodFactory = Callable[..., Method]

#: Built-in names come from the catalog (no import); ``get`` imports the one family module it needs.
METHODS: Registry[MethodFactory] = Registry("method", lazy=builtin_modules(), entry_points=ENTRY_POINT_GROUP)


def register_method(name: str, factory: MethodFactory, *, origin: str | None = None) -> MethodFactory:
    """Add a method factory under ``name`` (a code-level alternative to the entry point)."""
    return METHODS.register(name, factory, origin=origin or caller_origin(1))


def available_methods() -> dict[str, str]:
    """Method name -> origin ("builtin", "runtime" or "plugin:module:attr")."""
    return METHODS.origins()


def declared_methods() -> dict[str, str]:
    """Method name -> origin, without importing any method's code: the catalog's built-ins, methods
    registered at run time and the entry-point plugins by their metadata (``available_methods``
    loads them, and leaves out a plugin that fails to load)."""
    return METHODS.declared()


def method_family(name: str) -> str | None:
    """The family of a built-in method (from the catalog, no import); None for a plugin or runtime
    method, whose family its code says (``create_method(name).family``)."""
    entry = BUILTIN_METHODS.get(name)
    return None if entry is None else entry.family


def _plugin_call(name: str, what: str, call: Callable[[], object]) -> object:
    """Run a method's own code; a non-scrbench exception of a plugin becomes one line."""
    try:
        return call()
    except (ScrbenchError, KeyboardInterrupt):
        raise
    except BaseException as exc:  # a plugin's sys.exit() must not end the tool silently
        if METHODS.origin(name) == BUILTIN:
            raise
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise ScrbenchError(f"method {name!r} ({METHODS.origin(name)}): {what} failed: {type(exc).__name__}"
                            + (f": {detail}" if detail else "")) from exc


def create_method(name: str, profile: str | Profile = "cpu", device: str | None = None) -> Method:
    """The method registered as ``name``, configured with ``profile``; ``device`` (None: CUDA when
    present) is where it runs, which changes neither its configuration nor its hash."""
    factory = METHODS.get(name)
    method = _plugin_call(name, "its factory", lambda: factory(profile=get_profile(profile), device=device))
    if not isinstance(method, Method):
        raise ScrbenchError(f"method factory for {name!r} returned {type(method).__name__}, not a Method")
    method.name = name
    return method


def check_method(method: Method) -> None:
    """``method.check()`` and its configuration (hash, description), with a plugin's own exceptions as
    one line (the runner calls this while planning, so a bad file or a broken plugin stops a suite
    before anything runs)."""
    _plugin_call(method.name, "check()", method.check)
    _plugin_call(method.name, "its configuration", lambda: (method.config_hash, method.describe(), method.family))


def reset_for_tests() -> None:
    """Forget plugins and runtime entries (tests install plugins at run time)."""
    METHODS.reset_plugins()
