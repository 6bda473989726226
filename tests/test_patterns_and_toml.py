"""Issue 33 item 9 (the non-claims parts): `--method-from` patterns are matched in linear work, without a
backtracking regex, and TOML nested past the parser's depth (suite files, claims files, `--set`) is one
line, not the parser's traceback."""

from __future__ import annotations

import random
import re

import pytest

from scrbench.benchmark.cli import main
from scrbench.benchmark.presentation.claims import load_claims
from scrbench.benchmark.results.external import NamePattern
from scrbench.benchmark.suites import load_suite, parse_settings
from scrbench.errors import DataError
from scrbench.files import parse_toml

DEEP = 3000  # far past tomllib's recursion: arrays or inline tables inside each other


def _regex_of(pattern: str, scene: str | None):
    """The backtracking regex the matcher replaced (the oracle for which split is chosen)."""
    out = []
    for part in re.split(r"(\{[^{}]*\})", pattern):
        if part == "{method}":
            out.append(r"(?P<method>.+)")
        elif part == "{scene}":
            out.append(re.escape(scene or ""))
        else:
            out.append(".*".join(re.escape(p) for p in part.split("*")))
    return re.compile("".join(out), re.DOTALL)


def test_a_pattern_of_many_stars_is_linear_work():
    stars = 40
    pattern = NamePattern("*a" * stars + "{method}b")
    assert pattern.steps == 0  # work is counted (before any match: a backtracking regex never returns here)
    assert pattern.match("a" * stars + "xb", {}) == ("", "x")
    assert pattern.steps > 0  # the work of the last match (reset by each)
    name = "a" * 400 + "c"  # ends without the `b`: a backtracking regex tries every split of the a's
    assert pattern.match(name, {}) is None
    pieces = 2 * stars + 2  # "any", "a" per star, then {method} and "b"
    assert pattern.steps <= 2 * pieces * (len(name) + 1), pattern.steps
    # with {scene}: the work is per scene name tried
    scenes = {f"s{i}": f"s{i}" for i in range(5)}
    pattern = NamePattern("{scene}" + "*_" * stars + "{method}.txt")
    assert pattern.match("s3" + "_" * 300 + "x.tx", scenes) is None
    assert pattern.steps <= len(scenes) * 2 * (2 * stars + 3) * (300 + 6 + 1)


def test_the_split_is_the_one_the_regex_chose():
    scenes = {"apt1_kitchen": "apt1_kitchen", "apt1": "apt1"}
    assert NamePattern("{scene}_{method}.txt").match("apt1_kitchen_dsac_rgb.txt", scenes) == \
        ("apt1_kitchen", "dsac_rgb")  # the longest scene name first, as before
    assert NamePattern("{method}_*.txt").match("as_1_2.txt", {}) == ("", "as_1")  # greedy, as `.+` was
    assert NamePattern("*_{method}.txt").match("as_1_2.txt", {}) == ("", "2")
    assert NamePattern("{method}.txt").match(".txt", {}) is None  # a method has one character at least
    rng = random.Random(5)
    alphabet = "ab_."
    for _ in range(3000):  # random patterns and names, small enough for the regex
        pattern = "".join(rng.choice(["a", "b", "_", "*", "."]) for _ in range(rng.randint(0, 4)))
        cut = rng.randint(0, len(pattern))
        pattern = pattern[:cut] + "{method}" + pattern[cut:]
        name = "".join(rng.choice(alphabet) for _ in range(rng.randint(0, 8)))
        hit = _regex_of(pattern, None).fullmatch(name)
        assert NamePattern(pattern).match(name, {}) == (None if hit is None else ("", hit.group("method"))), \
            (pattern, name)


def test_deeply_nested_toml_is_one_line_wherever_it_is_read(tmp_path, capsys):
    arrays = "[" * DEEP + "]" * DEEP
    tables = "{a=" * DEEP + "1" + "}" * DEEP
    for value in (arrays, tables):
        with pytest.raises(DataError, match=r"x\.toml: what: arrays or inline tables nested too deeply"):
            parse_toml(f"v = {value}\n", tmp_path / "x.toml", "what")
        claims = tmp_path / "claims.toml"
        claims.write_text(f'[[claim]]\nid = "a"\nx = {value}\n')
        with pytest.raises(DataError, match="not a TOML claims file: arrays or inline tables nested too deeply"):
            load_claims([claims])
        assert main(["claims", str(claims), "--store", str(tmp_path / "none.sqlite")]) != 0
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "nested too deeply" in err and "Traceback" not in err
        suite = tmp_path / "suite.toml"
        suite.write_text(f'name = "x"\nmethods = ["ace"]\nscenes = ["synthetic:outdoor"]\nx = {value}\n')
        with pytest.raises(DataError, match="malformed suite file: arrays or inline tables nested too deeply"):
            load_suite(suite)
        # a --set value nested that deep is text, which the field's own check then refuses in one line
        assert parse_settings([f"egfs.tau={value}"], "--set") == {"egfs.tau": value}
    # an ordinary syntax error keeps the parser's own words
    with pytest.raises(DataError, match=r"x\.toml: what: Expected '=' after a key"):
        parse_toml("a b\n", tmp_path / "x.toml", "what")
