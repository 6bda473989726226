"""Tests fail when the project's code is broken: they import its modules for real (no
``importorskip`` of ``scrbench``, no "method not registered" skip that would turn a broken import
into a skip), and the only skips left are for absent optional tools (Chromium, git, pdflatex, a
bind mount, the shared KITTI data), each with its reason."""

from __future__ import annotations

import ast
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def _calls(name: str) -> list[tuple[Path, ast.Call]]:
    found = []
    for path in sorted(TESTS.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == name:
                found.append((path, node))
    return found


def _where(path: Path, node: ast.AST) -> str:
    return f"{path.relative_to(TESTS)}:{node.lineno}"


def _text(node: ast.Call) -> str:
    parts = [a.value for a in node.args if isinstance(a, ast.Constant) and isinstance(a.value, str)]
    parts += [k.value.value for k in node.keywords if isinstance(k.value, ast.Constant)]
    return " ".join(str(p) for p in parts)


def test_the_projects_own_modules_are_imported_not_skipped():
    own = [_where(p, c) for p, c in _calls("importorskip") if "scrbench" in _text(c)]
    assert own == [], "import the project's modules for real (a broken import must fail): " + ", ".join(own)
    unregistered = [_where(p, c) for p, c in _calls("skip") if "registered" in _text(c)]
    assert unregistered == [], "a built-in method that is not registered is a failure: " + ", ".join(unregistered)


def test_every_skip_says_why():
    missing = [_where(p, c) for p, c in _calls("importorskip") if not any(k.arg == "reason" for k in c.keywords)]
    missing += [_where(p, c) for p, c in _calls("skipif") if not any(k.arg == "reason" for k in c.keywords)]
    missing += [_where(p, c) for p, c in _calls("skip") if not (c.args or c.keywords)]
    assert missing == [], "give the skip its reason: " + ", ".join(missing)
