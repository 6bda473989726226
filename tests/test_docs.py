"""The docs/ pages against the code they describe: profile fields and values, thresholds, citations."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pytest

from scrbench.benchmark.scoring.thresholds import THRESHOLDS
from scrbench.methods.profiles import COMMON_FIELDS, PROFILE_NAMES, PROFILES, family_fields

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
CODE_FOLDERS = ("benchmark", "methods", "datasets", "src/scrbench", "tests")


def _table(page: str, heading: str) -> list[list[str]]:
    """Body rows (cells stripped of spaces and backticks) of the first table under ``heading``."""
    text = (DOCS / page).read_text()
    section = text.split(f"\n{heading}\n", 1)[1]
    rows = []
    for line in section.splitlines():
        if line.startswith("|"):
            rows.append([c.strip().strip("`") for c in line.strip().strip("|").split("|")])
        elif rows:
            break
    assert len(rows) > 2, f"no table under {heading!r} in {page}"
    return rows[2:]  # header and separator


def _value(cell: str):
    """A table cell as a value: true/false, a number with thousands separators, a/b, or text."""
    if cell in ("true", "false"):
        return cell == "true"
    plain = cell.replace(",", "")
    if re.fullmatch(r"[0-9.]+/[0-9.]+", plain):
        a, b = plain.split("/")
        return float(a) / float(b)
    try:
        return float(plain)
    except ValueError:
        return cell


def _same(documented, actual, where) -> None:
    if isinstance(actual, (bool, str)):
        assert documented == actual, where
    else:
        assert math.isclose(documented, actual, rel_tol=1e-12), (*where, documented, actual)


def test_profile_table_has_every_common_field_with_its_values():
    rows = {row[0]: row for row in _table("profiles.md", "## Fields")}
    fields = [f.name for f in dataclasses.fields(PROFILES["paper"]) if f.metadata["scope"] != "name"]
    assert sorted(rows) == sorted(fields) == sorted(COMMON_FIELDS), "docs/profiles.md: one row per common field"
    for field in fields:
        for column, profile in enumerate(PROFILE_NAMES, start=1):
            _same(_value(rows[field][column]), getattr(PROFILES[profile], field), (field, profile))


@pytest.mark.parametrize(("family", "heading"), [("ace", "## ACE's fields (`methods/ace/config.py`)"),
                                                 ("egfs", "## EGFS's fields (`methods/egfs/config.py`)")])
def test_each_family_table_has_its_declared_fields_with_their_values(family, heading):
    rows = {row[0]: row for row in _table("profiles.md", heading)}
    declared = family_fields(family)
    assert sorted(rows) == sorted(f.dotted for f in declared), f"docs/profiles.md: one row per {family} field"
    for f in declared:
        assert rows[f.dotted][1] == f.key, f.dotted
        for column, profile in enumerate(PROFILE_NAMES, start=2):
            _same(_value(rows[f.dotted][column]), PROFILES[profile].value(f), (f.dotted, profile))
            assert PROFILES[profile].value(f) == PROFILES[profile].of(family).as_dict()[f.name]


def _length_m(cell: str) -> float:
    number, unit = cell.split()
    return float(number) * {"cm": 0.01, "m": 1.0}[unit]


def test_threshold_table_matches_the_registry():
    rows = _table("scoring.md", "## Recalls and thresholds")
    assert rows
    for row in rows:
        name = row[0].split()[0].strip("`")
        assert name in THRESHOLDS, name
        assert math.isclose(_length_m(row[1]), THRESHOLDS.get(name).t_m), name
        assert math.isclose(float(row[2].split()[0]), THRESHOLDS.get(name).r_deg), name


def _code_files():
    for folder in CODE_FOLDERS:
        yield from (ROOT / folder).rglob("*.py")


def test_code_cites_existing_docs_pages_only():
    cited = set()
    outside = "|".join(re.escape(n) for n in ("FACTS" + ".md", "DESIGN" + ".md"))
    for path in _code_files():
        text = path.read_text()
        assert not re.search(outside, text), f"{path} cites a file outside the repository"
        cited |= set(re.findall(r"docs/([A-Za-z_]+\.md)", text))
    missing = sorted(name for name in cited if not (DOCS / name).is_file())
    assert not missing, f"cited but absent: {missing}"


@pytest.mark.parametrize("page", sorted(p.name for p in DOCS.glob("*.md")))
def test_pages_link_to_existing_pages(page):
    links = re.findall(r"\]\(([^)#]+\.md)\)", (DOCS / page).read_text())
    assert all((DOCS / link).is_file() for link in links), (page, links)


def test_index_lists_every_page():
    index = (DOCS / "README.md").read_text()
    pages = sorted(p.name for p in DOCS.glob("*.md") if p.name != "README.md")
    assert pages and all(f"]({name})" in index for name in pages)


def _repository_text() -> str:
    parts = [p.read_text(errors="replace") for p in _code_files()]
    parts += [p.read_text() for p in (ROOT / "benchmark" / "suites").glob("*.toml")]
    return "\n".join(parts)


@pytest.mark.parametrize("page", sorted(p.name for p in DOCS.glob("*.md")))
def test_pages_cite_files_tests_and_names_that_exist(page):
    """A page that cites a measurement cites something that exists: every repository path in
    backticks (``tests/x.py::test_y`` with its test), and every constant-style NAME it mentions
    (a placeholder such as a never-committed ``SOME_MEASUREMENT`` fails here)."""
    text = (DOCS / page).read_text()
    roots = "benchmark|methods|datasets|tests|src|results/reference|results/baselines|docs"
    for ref in re.findall(rf"`((?:{roots})/[^`\s]+?)`", text):
        path, _, test = ref.partition("::")
        target = ROOT / path.rstrip("/")
        assert target.exists() or "<" in path or "*" in path, (page, ref)
        if test:
            assert re.search(rf"^def {re.escape(test)}\(", target.read_text(), re.M), (page, ref)
    known = _repository_text()
    # capitals in a command line are its metavariables (`scrbench download indoor6 --from THAT_FOLDER`)
    prose = re.sub(r"`(?:scrbench|python|tox|pip) [^`]*`", "", text)
    for name in set(re.findall(r"\b[A-Z][A-Z0-9]*(?:_[A-Z0-9]+)+\b", prose)):
        assert name in known, (page, name)
