"""One writer: every file the project writes goes through ``scrbench.files`` (atomic writers, the one
figure saver), so a full disk or a kill mid-write never leaves a truncated file behind. The code is
scanned for direct writes: ``Path.write_text/write_bytes``, ``open`` for writing, and ``savefig`` /
``np.save*`` / ``torch.save`` into anything but an in-memory buffer handed to an atomic writer or
``atomic_output``'s temporary path."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FOLDERS = ("benchmark", "methods", "datasets", "src/scrbench")
#: The writer itself.
WRITER = REPO / "src" / "scrbench" / "files.py"
#: Direct writes left, each with its reason (the owner of the file may move them).
LEFT = {
    # a benchmark's throwaway scene of thousands of frames in a fresh temporary folder
    "benchmark/perf/fixtures.py",
    # a marker inside the temporary unpack folder that is renamed into place as a whole
    "datasets/download/pipeline.py",
}
SAVERS = {"savefig", "save", "savez", "savez_compressed"}


def _call_name(node: ast.AST) -> str:
    func = node.func if isinstance(node, ast.Call) else None
    return func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else ""


def _buffers(function: ast.AST) -> set[str]:
    """Names bound to ``io.BytesIO()`` or to ``scrbench.files.atomic_output``'s temporary path in
    ``function``: what a saver may write into."""
    out = set()
    for node in ast.walk(function):
        if isinstance(node, ast.Assign) and _call_name(node.value) == "BytesIO":
            out |= {t.id for t in node.targets if isinstance(t, ast.Name)}
        if (isinstance(node, ast.withitem) and _call_name(node.context_expr) == "atomic_output"
                and isinstance(node.optional_vars, ast.Name)):
            out.add(node.optional_vars.id)
    return out


def _direct_writes(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), str(path))
    found = []
    scopes = [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))] + [tree]
    seen: set[int] = set()
    for scope in scopes:
        buffers = _buffers(scope)
        for node in ast.walk(scope):
            if not isinstance(node, ast.Call) or id(node) in seen:
                continue
            func = node.func
            name = _call_name(node)
            # np.save(target, ...), fig.savefig(target), torch.save(obj, target): a buffer among the arguments
            into_buffer = any(isinstance(a, ast.Name) and a.id in buffers for a in node.args[:2])
            mode = next((a.value for a in node.args[1:2] if isinstance(a, ast.Constant)), None)
            mode = next((k.value.value for k in node.keywords if k.arg == "mode" and isinstance(k.value, ast.Constant)),
                        mode)
            if (name in ("write_text", "write_bytes")
                    or (name == "open" and isinstance(mode, str) and set(mode) & set("wax"))
                    or (name in SAVERS and isinstance(func, ast.Attribute) and not into_buffer)):
                seen.add(id(node))
                found.append(f"{path.relative_to(REPO)}:{node.lineno} {name}")
    return found


def test_every_file_is_written_through_scrbench_files():
    found = []
    for folder in FOLDERS:
        for path in sorted((REPO / folder).rglob("*.py")):
            if path != WRITER and str(path.relative_to(REPO)) not in LEFT:
                found += _direct_writes(path)
    assert found == [], "write through scrbench.files (atomic_write_bytes/_text, save_figure):\n" + "\n".join(found)


def test_the_scan_sees_a_direct_write(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("import io\nimport numpy as np\n\ndef f(p, fig):\n    p.write_text('x')\n"
                     "    fig.savefig(p)\n    buf = io.BytesIO()\n    np.save(buf, 1)\n    open(p, 'w')\n")
    global REPO
    saved, REPO = REPO, tmp_path
    try:
        assert [line.split(" ")[1] for line in _direct_writes(probe)] == ["write_text", "savefig", "open"]
    finally:
        REPO = saved


def test_atomic_output_keeps_the_name_and_leaves_nothing_on_failure(tmp_path):
    import pytest
    import torch

    from scrbench.files import atomic_output

    state = {"w": torch.arange(8, dtype=torch.float16)}
    torch.save(state, tmp_path / "direct.pt")
    (tmp_path / "a").mkdir()
    with atomic_output(tmp_path / "a" / "direct.pt") as tmp:
        torch.save(state, tmp)
    # torch.save names its records after the file: same name, same bytes as a save in place
    assert (tmp_path / "a" / "direct.pt").read_bytes() == (tmp_path / "direct.pt").read_bytes()
    with pytest.raises(RuntimeError), atomic_output(tmp_path / "b" / "head.pt") as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("killed mid-write")
    assert list((tmp_path / "b").iterdir()) == []  # no file, no temporary folder
