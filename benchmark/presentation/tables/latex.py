"""LaTeX of a table as the paper prints it, through pandas' ``Styler.to_latex``.

booktabs rules, method groups as ``\\multirow`` row labels separated by ``\\midrule``, a header row
per dataset block (``\\multicolumn``) over its scenes, Size and Mapping Time columns where the paper
has them, best numbers in bold and second best underlined, missing cells as ``-``. Measured rows add
a Seeds column, and a marker (a superscript letter) on every row made otherwise than the paper's
rows (backbone, expander, pose solver, profile), explained in a footnote under the table.
Needs ``\\usepackage{booktabs,multirow,adjustbox}`` in the document (``PREAMBLE``; each file's first
line says so). A table wider than the text is scaled down to the text width by ``adjustbox``'s
``max width`` (never a small table up, unlike ``\\resizebox{\\textwidth}``, nor below its need);
labels are ``tab:<suite>-<table>``, so the tables of two suites can sit in one document.
"""

from __future__ import annotations

import itertools
import re
import string

import pandas as pd

from scrbench.benchmark.presentation.tables.build import (
    CACHED_TIME_MARK,
    CACHED_TIME_NOTE,
    IMPORTED,
    WideTable,
    reference_note,
    regime_footnote,
)
from scrbench.benchmark.presentation.tables.rows import REFERENCE_MARK
from scrbench.benchmark.results.provenance import PAPER_PROVENANCE, describe
from scrbench.names import path_component

#: The LaTeX packages every generated table needs (the first line of each .tex names them too).
PACKAGES = ("booktabs", "multirow", "adjustbox")
PREAMBLE = "".join(f"\\usepackage{{{p}}}\n" for p in PACKAGES)
_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
    "{": r"\{", "}": r"\}", "~": r"$\sim$", "^": r"\textasciicircum{}", "±": r"$\pm$",
    "†": r"$\dagger$",
    REFERENCE_MARK: r"$^\ddagger$",
}
_MARK_CSS = {"best": "textbf: --rwrap;", "second": "underline: --rwrap;", "": ""}


def escape(text: str) -> str:
    """``text`` as LaTeX prints it literally: its special characters escaped, a `code span` in
    typewriter type, and every ``--`` kept as two hyphens (``-{}-``: LaTeX would set an en dash, so
    ``--cold-times`` would read as "–cold-times")."""
    out = "".join(_LATEX_SPECIAL.get(ch, ch) for ch in str(text))
    out = re.sub(r"`([^`]+)`", r"\\texttt{\1}", out)
    return re.sub(r"-(?=-)", "-{}", out)


def _cell(text: str) -> str:
    """A cell's text ("17/0.3", "52.9", "-", "inf/inf", "17 ± 2/0.3 ± 0.1") in LaTeX."""
    return re.sub(r"(?<![A-Za-z])inf(?![A-Za-z])", r"$\\infty$", escape(text))


def _letters():
    for n in range(1, 4):
        for combo in itertools.product(string.ascii_lowercase, repeat=n):
            yield "".join(combo)


def row_notes(wide: WideTable) -> tuple[dict[tuple[str, str], str], dict[str, str]]:
    """(row -> marker letter, letter -> note): a letter for each distinct way rows were made
    otherwise than the paper's (imported rows included)."""
    markers: dict[tuple[str, str], str] = {}
    notes: dict[str, str] = {}
    by_text: dict[str, str] = {}
    letters = _letters()
    for row in wide.cells.index:
        info = wide.rows.get(tuple(row))
        if info is None or info.reference or not (info.differences or info.source == IMPORTED):
            continue  # a reference row has its own marker and footnote (``build.reference_note``)
        text = info.note()
        if text not in by_text:
            by_text[text] = next(letters)
            notes[by_text[text]] = text
        markers[tuple(row)] = by_text[text]
    return markers, notes


def _caption(wide: WideTable) -> str:
    spec = wide.spec
    text = f"{spec.caption} Reported: published numbers; measured: this harness"
    if wide.rows:
        text += " (mean over the Seeds column's seeds)"
        if any("±" in str(v) or "[" in str(v) for v in wide.cells.to_numpy().ravel()):
            text += ", ± standard deviation over seeds, [low, high] the 95 % bootstrap interval over " \
                    "queries where one seed ran"
    text += ". Best in bold" + (", second underlined." if "second" in spec.marks else ".")
    if wide.rows:
        text += (" A measured number is marked only where the 95 % interval of its difference to the next "
                 "row's clears 0 (paired bootstrap).")
    return text


def table_label(table: str, suite: str | None = None, variant: str = "") -> str:
    """``tab:<suite>-<table>[-<variant>]`` (``tab:<table>`` without a suite): unique per suite and
    per variant (``spread``), so two suites' tables can be included in one document."""

    parts = [path_component(suite)] if suite else []
    parts += [table.replace("_", "-")] + ([variant] if variant else [])
    return "tab:" + "-".join(parts)


def claims_to_latex(table: pd.DataFrame, caption: str = "The paper's claims, judged on this suite's runs",
                    label: str = "tab:claims") -> str:
    """The claims table (``claims.ClaimResults.table()``): one row per claim and scope, with the values,
    A - B and its interval, the seeds, the verdict under the family-wise procedure, the interval's own
    verdict ("Alone") and the p-values (the basis stays in the CSV: it is a sentence)."""
    def number(v) -> str:
        if v is None or pd.isna(v):
            return "-"
        v = float(v)
        return r"$\infty$" if v == float("inf") else (r"$-\infty$" if v == float("-inf") else f"{v:.3g}")

    lines = ["% scrbench claims table; needs \\usepackage{booktabs,adjustbox}",
             "\\begin{table}", "\\centering", f"\\caption{{{escape(caption)}: A - B with its 95 \\% interval "
             "(paired bootstrap over queries and seeds).}", f"\\label{{{label}}}",
             "\\begin{adjustbox}{max width=\\textwidth}", "\\begin{tabular}{llllrrrrrl}", "\\toprule",
             "Claim & Scope & Verdict & Alone & A & B & A - B & 95 \\% interval & p (adj.) & Seeds \\\\", "\\midrule"]
    previous = None
    for r in table.itertuples(index=False):
        if previous is not None and r.id != previous:
            lines.append("\\midrule")
        verdict = escape(r.verdict)
        if r.scope == "claim":
            verdict = f"\\textbf{{{verdict}}}"
        interval = "-" if pd.isna(r.ci_low) else f"[{number(r.ci_low)}, {number(r.ci_high)}]"
        alone = escape(getattr(r, "verdict_unadjusted", r.verdict))
        p = number(getattr(r, "p_value", None))
        p_adj = getattr(r, "p_adjusted", None)
        if p_adj is not None and not pd.isna(p_adj):
            p += f" ({number(p_adj)})"
        lines.append(" & ".join([escape(r.id) if r.id != previous else "", escape(r.scope), verdict, alone,
                                 number(r.a_value), number(r.b_value), number(r.diff), interval, p,
                                 f"{r.n_seeds_a}/{r.n_seeds_b}"]) + " \\\\")
        previous = r.id
    lines += ["\\bottomrule", "\\end{tabular}", "\\end{adjustbox}", "\\end{table}"]
    return "\n".join(lines) + "\n"


def to_latex(wide: WideTable, caption: str | None = None, label: str | None = None,
             fit_width: bool = True) -> str:
    """The table environment; ``fit_width`` lets a tabular wider than the text shrink to the text width
    (``adjustbox``'s ``max width``: a table that fits keeps its size, as wide tables with measured
    scenes need)."""
    spec = wide.spec
    cells = wide.cells.copy()
    markers, notes = row_notes(wide)
    # the two header levels: block titles over scene names; Size / Mapping Time have no block
    cells.columns = pd.MultiIndex.from_tuples([(escape(a), escape(b)) for a, b in cells.columns])
    out = {row for row, info in wide.rows.items() if info.out_of_regime}
    cells.index = pd.MultiIndex.from_tuples(
        [(escape(g), escape(m) + (f"\\textsuperscript{{{markers[(g, m)]}}}" if (g, m) in markers else "")
          + ("\\textsuperscript{\\dag}" if (g, m) in out else ""))
         for g, m in cells.index])
    marks = wide.marks.copy()
    marks.index, marks.columns = cells.index, cells.columns
    styler = cells.style.format(_cell).apply(lambda _: marks.map(_MARK_CSS.get), axis=None)
    styler = styler.hide(names=True, axis="index")
    caption_text = caption or escape(_caption(wide))
    text = styler.to_latex(
        hrules=True,
        column_format="ll" + "c" * cells.shape[1],
        multirow_align="c",
        multicol_align="c",
        clines="skip-last;data",
        caption=caption_text,
        label=label or table_label(spec.name),
        position_float="centering",
        environment="table",
    )
    # booktabs has its own rule between groups; no rule right above the bottom one
    text = re.sub(r"\\cline\{[0-9-]+\}\n\\bottomrule", r"\\bottomrule", text)
    text = re.sub(r"\\cline\{[0-9-]+\}", r"\\midrule", text)
    text = f"% scrbench table {spec.name}; needs \\usepackage{{{','.join(PACKAGES)}}}\n" + text
    if fit_width:
        text = text.replace("\\begin{tabular}", "\\begin{adjustbox}{max width=\\textwidth}\n\\begin{tabular}", 1)
        text = text.replace("\\end{tabular}", "\\end{tabular}\n\\end{adjustbox}", 1)
    if spec.show_size_time and any(str(v).endswith(CACHED_TIME_MARK) for v in wide.cells[("", "Mapping Time")]):
        text = text.replace("\\end{table}", "\\par\\smallskip{\\footnotesize " + CACHED_TIME_MARK + " "
                            + escape(CACHED_TIME_NOTE) + "}\n\\end{table}", 1)
    reference = reference_note(wide)
    if reference:
        text = text.replace("\\end{table}", "\\par\\smallskip{\\footnotesize " + escape(reference) + ".}\n\\end{table}",
                            1)
    if wide.times:  # the machine state the measured times were taken at: what they are read against
        text = text.replace("\\end{table}", "\\par\\smallskip{\\footnotesize "
                            + escape(wide.times[:1].upper() + wide.times[1:]) + ".}\n\\end{table}", 1)
    if notes:
        paper = describe(PAPER_PROVENANCE, tuple(PAPER_PROVENANCE))
        lines = [f"\\textsuperscript{{{letter}}} {escape(note)}" for letter, note in notes.items()]
        footnote = ("\\par\\smallskip{\\footnotesize Rows made otherwise than the paper's (" + escape(paper)
                    + "): " + "; ".join(lines) + ".}\n")
        text = text.replace("\\end{table}", footnote + "\\end{table}", 1)
    regime = regime_footnote(wide)
    if regime:
        text = text.replace("\\end{table}", "\\par\\smallskip{\\footnotesize \\dag{} " + escape(regime)
                            + "}\n\\end{table}", 1)
    if wide.budget_notes:
        text = text.replace("\\end{table}", "\\par\\smallskip{\\footnotesize Budgets: "
                            + escape("; ".join(wide.budget_notes)) + ".}\n\\end{table}", 1)
    return text

