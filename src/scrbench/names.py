"""Names that end up in paths: suite, scene and method names, and the files and folders built from them.

Results are filed under their names (``<out>/models/<suite>/<method>/<scene>/...``, report pages
``scene-<scene>.html``, plots, figures, baselines ``<suite>.json``), and those names come from files
a user or a plugin wrote: a suite's ``name``, a scene's ``scene.json``, an entry point. Joined as
they are, ``/tmp/x`` or ``../../x`` would write (and the runner would delete) outside the output
folder, ``Kings College`` and ``Kings_College`` would share one page, ``Chess`` and ``chess`` one
folder on a case-insensitive disk, and two 100-character names one file name too long to create.
So every name passes two gates:

- the naming rules: ``check_name`` for names typed on the command line or looked up in a registry
  (``run --name``, ``score --suite`` / ``--method``, method and plugin names: letters, digits,
  ``. _ + -``, not starting with a dot, at most ``MAX_NAME`` characters), ``check_label`` for names
  that come from data files (a suite file's ``name``, a scene's ``scene.json``: a non-empty string of
  at most ``MAX_NAME`` characters without control characters); anything else is one line.
- ``path_component`` / ``file_name``, the one mapping from names to file names: a *plain* name
  (lower-case letters, digits, ``. _ + -``, not starting with a dot, not ending like a hash) is
  kept as it is, so ``ace``, ``synthetic_indoor`` and ``ci`` stay readable; any other name becomes
  its safe characters plus ``-`` and 8 hex digits of the SHA-256 of the exact name. Two names never
  share a file: plain names are distinct as they are, never end like a hashed one, and differ in
  more than case; hashed names differ in their hash. ``file_name`` joins several names with ``@``,
  which no component holds, and caps the result (``MAX_FILE_NAME``) so that a temporary file beside
  it still fits the file system's 255 bytes.

``inside`` then resolves every computed path and refuses one that does not lie under its root (a
symbolic link inside the output folder pointing elsewhere), before anything is written or removed.
"""

from __future__ import annotations

import hashlib
import re
import unicodedata
from pathlib import Path

from scrbench.errors import ScrbenchError

MAX_NAME = 100
SAFE_NAME = re.compile(r"^[A-Za-z0-9_+-][A-Za-z0-9._+-]*$")
#: Names kept as they are in file names: lower case (a case-insensitive disk cannot merge two of them)
#: and not ending like a hashed name (``-`` and 8 hex digits), so neither kind can collide with the other.
PLAIN_NAME = re.compile(r"^(?![A-Za-z0-9._+-]*-[0-9a-f]{8}$)[a-z0-9_+-][a-z0-9._+-]*$")
HASH_DIGITS = 8
#: Longest file name ``file_name`` returns: 255 bytes (ext4, APFS, NTFS) less room for the atomic
#: writers' temporary name beside it (``.<name>.tmp<pid>``) and a caller's short suffix.
MAX_FILE_NAME = 200
#: Joins the names of one file name: no path component holds it, so the parts read back unambiguously.
JOIN = "@"


def shown(value: object, limit: int = 60) -> str:
    """``repr(value)``, shortened: how an error line quotes a name (control characters escaped)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 4] + "...'"


def has_control(text: str) -> bool:
    """Whether ``text`` holds a control character (NUL, newline, escape, ...)."""
    return any(unicodedata.category(ch) == "Cc" for ch in text)


def check_label(kind: str, name: object) -> str:
    """``name`` if it can name a ``kind`` (suite, scene, method, ...), else a one-line ScrbenchError."""
    if not isinstance(name, str) or not name.strip():
        raise ScrbenchError(f"{kind} name must be a non-empty string, got {shown(name)}")
    if len(name) > MAX_NAME:
        raise ScrbenchError(f"{kind} name {shown(name)} is {len(name)} characters long; at most {MAX_NAME}")
    if has_control(name):
        raise ScrbenchError(f"{kind} name {shown(name)} holds control characters")
    return name


def check_name(kind: str, name: object, pattern: re.Pattern[str] = SAFE_NAME) -> str:
    """``name`` if it is a valid name of a ``kind`` looked up by name (a method, a plugin, a backbone),
    else a one-line ScrbenchError naming the rule: ``check_label``'s (type, length, control characters),
    then the letters allowed."""
    name = check_label(kind, name)
    if not pattern.match(name):
        raise ScrbenchError(f"invalid {kind} name {shown(name)}: use letters, digits and . _ + - (not starting "
                            f"with a dot), at most {MAX_NAME} characters")
    return name


def name_hash(name: str) -> str:
    """The short hash of the exact ``name`` that a derived file name carries."""
    return hashlib.sha256(str(name).encode("utf-8", "surrogatepass")).hexdigest()[:HASH_DIGITS]


def is_path_component(name: str) -> bool:
    """Whether ``name`` is kept as it is in file names (plain: see the module docstring)."""
    return bool(PLAIN_NAME.match(name)) and len(name) <= MAX_NAME


def path_component(name: str) -> str:
    """``name`` as one safe path component of at most ``MAX_NAME`` + 9 characters (see the module
    docstring); distinct names stay distinct."""
    name = str(name)
    if is_path_component(name):
        return name
    safe = re.sub(r"[^A-Za-z0-9._+-]", "_", name)[:MAX_NAME].lstrip(".") or "_"
    return f"{safe}-{name_hash(name)}"


def file_name(*names: str, prefix: str = "", suffix: str = "") -> str:
    """The one file name derived from user ``names`` (a scene page, a plot, a figure, a baseline): their
    ``path_component``s joined by ``JOIN``, between the caller's fixed ``prefix`` and ``suffix``
    (``scene-`` ... ``.html``). Longer than ``MAX_FILE_NAME``, the joined part is cut and a hash of it
    appended, one character longer than any uncut one, so a cut name never equals an uncut one."""
    joined = JOIN.join(path_component(n) for n in names)
    room = MAX_FILE_NAME - len(prefix) - len(suffix)
    if len(joined) > room:
        joined = f"{joined[: room - HASH_DIGITS]}-{name_hash(joined)}"
    return f"{prefix}{joined}{suffix}"


def inside(root: str | Path, path: str | Path) -> Path:
    """``path`` resolved, after checking that it lies under ``root`` (resolved too): a ScrbenchError
    otherwise, so nothing is written or removed outside the folder it belongs to."""
    base = Path(root).resolve()
    target = Path(path).resolve()
    if target != base and base not in target.parents:
        raise ScrbenchError(f"refusing to use {path}: it lies outside {root} (resolved: {target})")
    return target


def path_under(root: str | Path, *names: str) -> Path:
    """``root/<component>/<component>/...`` of ``names`` (each mapped by ``path_component``), checked
    with ``inside``; returns the unresolved path (what the user recognises in messages)."""
    path = Path(root).joinpath(*(path_component(n) for n in names))
    inside(root, path)
    return path
