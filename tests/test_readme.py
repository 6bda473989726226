"""The README cannot go stale: the figures it quotes are the rendering of the committed figures file
(written by a real `scrbench run --record-figures`), and every command line it shows names only
commands and options that exist."""

from __future__ import annotations

import re
from pathlib import Path

import click
import pytest

from scrbench.benchmark.cli import COMMANDS, LazyGroup, cli
from scrbench.benchmark.presentation.figures import (
    BLOCK_END,
    BLOCK_START,
    load_figures,
    readme_block,
    render,
    update_readme,
)

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
FIGURES = ROOT / "docs" / "figures.json"


def test_readme_figures_are_the_recorded_ones():
    figures = load_figures(FIGURES)
    assert readme_block(README.read_text()) == render(figures), (
        "README's figures block is stale: "
        "python -m scrbench.benchmark.presentation.figures docs/figures.json README.md")
    # the file comes from a real run: every job of it accounted for, medians from stored results
    assert figures["jobs"] > 0 and figures["jobs_failed"] == 0 and figures["wall_s"] > 0
    assert figures["command"].startswith("scrbench run") and "--record-figures" in figures["command"]
    for per_scene in figures["medians"].values():
        for entry in per_scene.values():
            assert entry["n_seeds"] >= 1 and entry["median_t_cm"] is not None


def test_the_paragraph_under_the_figures_says_when_they_reverse_the_paper(capsys):
    """Issue 37 item 11: where the recorded demo figures put EGFS behind ACE on every generated scene
    (the reverse of the paper's headline: EGFS ahead on Cambridge and Indoor6), the paragraph under them
    says so, says why (heads out of regime) and where a run's regime is read; where they do not, it
    does not claim it."""
    medians = load_figures(FIGURES)["medians"]
    scenes = sorted(medians["ace"])
    trails = all(medians["egfs"][s]["median_t_cm"] > medians["ace"][s]["median_t_cm"] for s in scenes)
    text = README.read_text()
    paragraph = text[text.index(BLOCK_END):].split("\n\n")[1]
    words = " ".join(paragraph.split())
    assert ("reverse the paper's headline" in words) == trails
    assert ("EGFS trails ACE on both generated scenes" in words) == trails
    assert "out of regime" in words and "the regime columns of `scrbench runs`" in words


def test_the_figure_names_the_machines_calibration():
    figures = load_figures(FIGURES)
    with_calibration = {**figures, "calibration_gflops": 61.4, "load_avg_1min_at_start": 0.5}
    assert "calibration 61 GFLOP/s single-thread fp32 matmul, load" in render(with_calibration)
    assert "no calibration recorded" in render({k: v for k, v in figures.items() if k != "calibration_gflops"})


def test_update_rewrites_only_the_block(tmp_path):
    figures = load_figures(FIGURES)
    readme = tmp_path / "README.md"
    readme.write_text(f"before\n{BLOCK_START}\nold numbers\n{BLOCK_END}\nafter\n")
    assert update_readme(readme, figures) is True
    assert readme.read_text() == f"before\n{BLOCK_START}\n{render(figures)}\n{BLOCK_END}\nafter\n"
    assert update_readme(readme, figures) is False


def readme_commands(text: str) -> list[str]:
    """Every `scrbench ...` command line of the README: in fenced bash and indented code blocks
    (continuations joined) and in inline code spans."""
    found = []
    fenced = re.findall(r"```(?:bash|sh)?\n(.*?)```", text, re.S)
    indented = [line for line in re.sub(r"```.*?```", "", text, flags=re.S).replace("\\\n", " ").splitlines()
                if line.startswith("    ")]  # markdown's indented code blocks
    for block in [*fenced, "\n".join(indented)]:
        for line in block.replace("\\\n", " ").splitlines():
            for part in re.split(r"&&|;|\|", line.split("#")[0]):
                match = re.search(r"(?:^|\s)(scrbench(?:\s+\S+)+)", part)
                if match:
                    found.append(match.group(1).strip())
    for span in re.findall(r"`([^`\n]+)`", text):
        match = re.match(r"(?:[A-Z_]+=\S+\s+)*(scrbench(?:\s+\S+)+)$", span.strip())
        if match:
            found.append(match.group(1))
    return found


def _options(command: click.Command) -> set[str]:
    return {o for p in command.params for o in (*getattr(p, "opts", ()), *getattr(p, "secondary_opts", ()))}


def _check(line: str) -> list[str]:
    """What in ``line`` names no existing command or option."""
    tokens = [t for t in re.split(r"[\s\[\]]+", line) if t and t != "..."][1:]
    problems = []
    ctx = click.Context(cli)
    global_opts = _options(cli)
    command = None
    rest = []
    for i, token in enumerate(tokens):
        if token.startswith("-"):
            if token.split("=")[0] not in global_opts:
                problems.append(f"{line}: unknown global option {token}")
            continue
        name = token
        if name not in COMMANDS:
            problems.append(f"{line}: unknown command {name!r}")
            return problems
        command = LazyGroup.get_command(cli, ctx, name)
        rest = tokens[i + 1:]
        break
    if command is None:
        return problems
    if isinstance(command, click.Group) and rest and not rest[0].startswith("-"):
        choices = rest[0].strip("{}").split(",")
        subs = [command.commands.get(c) for c in choices]
        if any(s is None for s in subs):
            problems.append(f"{line}: unknown subcommand {rest[0]!r}")
            return problems
        known = set.intersection(*(_options(s) for s in subs))
    else:
        known = _options(command)
    for token in rest:
        if token.startswith("--") and token.split("=")[0] not in known:
            problems.append(f"{line}: {token.split('=')[0]} is not an option of it")
    return problems


def test_every_command_line_in_the_readme_exists():
    lines = readme_commands(README.read_text())
    assert len(lines) > 15
    problems = [p for line in lines for p in _check(line)]
    assert problems == []


@pytest.mark.parametrize("line,problem", [
    ("scrbench run --threads 1", "--threads is not an option"),
    ("scrbench tabels", "unknown command 'tabels'"),
    ("scrbench prepare cambrige RAW OUT", "unknown subcommand"),
])
def test_the_readme_check_catches_stale_advice(line, problem):
    assert any(problem in p for p in _check(line))


def test_the_figures_block_puts_the_reference_rows_last_with_their_marker():
    figures = load_figures(FIGURES)
    entry = {"median_t_cm": 90.0, "median_r_deg": 2.0, "n_seeds": 1}
    scenes = {s for per in figures["medians"].values() for s in per}
    medians = {**figures["medians"], "nearest-camera": dict.fromkeys(scenes, entry),
               "retrieval": dict.fromkeys(scenes, entry)}
    text = render({**figures, "medians": medians})
    rows = [line.split(" | ")[0].lstrip("| ") for line in text.splitlines() if line.startswith("| ")][2:]
    assert rows[-2:] == ["Retrieval‡", "Nearest camera (oracle)‡"]
    assert "‡ Reference rows, never ranked" in text
    without = {m: v for m, v in figures["medians"].items() if m not in ("retrieval", "nearest-camera")}
    assert "Reference rows" not in render({**figures, "medians": without})  # a run without them: no footnote
