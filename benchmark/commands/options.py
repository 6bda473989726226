"""Options every command spells the same way, with the defaults of ``scrbench.defaults`` in their help
(so ``--help`` states the real default), and their resolution at call time (environment variables
are read when the command runs, not when the module is imported)."""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click
from click.decorators import FC

from scrbench import defaults
from scrbench.errors import DataError
from scrbench.files import missing_reason
from scrbench.progress import set_quiet

#: What ``click.option(...)`` returns: a decorator that adds the option to a command function.
OptionDecorator = Callable[[FC], FC]

#: The largest integer SQLite stores (a run's id, a seed that is bound into a query).
INT64_MAX = 2**63 - 1
#: The most bootstrap resamples an option takes: 50 times the default. Time grows with them, and so
#: does each kept distribution (resamples x figures x 8 bytes per pair); beyond this a command would
#: run for hours or end in a MemoryError rather than give a steadier interval.
MAX_RESAMPLES = 100_000
#: A stored run's id, as SQLite can look it up (``AUTOINCREMENT`` ids start at 1).
RUN_ID = click.IntRange(1, INT64_MAX)
#: A seed of the bootstrap's random stream (NumPy's ``SeedSequence`` takes non-negative integers).
BOOTSTRAP_SEED = click.IntRange(0, INT64_MAX)


class FiniteFloatRange(click.FloatRange):
    """A ``FloatRange`` that refuses ``nan`` and ``inf`` (click's accepts both: ``nan`` passes every
    comparison, and ``--tol-median inf`` would pass any regression)."""

    name = "finite float range"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        number = super().convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return number


def run_id_spec(spec: str, what: str = "run id") -> str:
    """A positional argument that may be a run id (all digits): refused with one line when the id is
    beyond what SQLite stores, so a lookup never ends in an overflow traceback; returned unchanged."""
    if spec.isdigit() and not 1 <= int(spec) <= INT64_MAX:
        raise click.BadParameter(f"{what} {spec} is out of range (1..{INT64_MAX})")
    return spec


def exit_with(code: int) -> None:
    """Commands end with a status through this, so ``cli.main`` returns it instead of click swallowing it."""
    raise click.exceptions.Exit(code)


def store_option(help_text: str = "Results database", default_note: str | None = "") -> OptionDecorator:
    """``--store FILE``; its help ends with the default store and ``default_note`` (None: the option
    has no default store, e.g. ``compare --store`` switches to comparing inside one store)."""
    shown = help_text if default_note is None else f"{help_text} (default: {defaults.store_help()}{default_note})."
    return click.option("--store", type=click.Path(dir_okay=False, path_type=Path), default=None, help=shown)


def bootstrap_options(confidence_of: str, resamples_per: str) -> OptionDecorator:
    """``--confidence``, ``--resamples`` and ``--bootstrap-seed``: the paired bootstrap's options, shared by
    ``compare`` and ``claims`` (one machinery, scoring.bootstrap, so one spelling of its knobs)."""
    # lazy: loads pandas ~1.3 s (cold); not every user of this module needs it
    from scrbench.benchmark.scoring.bootstrap import DEFAULT_RESAMPLES, DEFAULT_SEED, MIN_RESAMPLES

    def decorate(f: FC) -> FC:
        for option in reversed((
            click.option("--confidence", type=click.FloatRange(0.5, 1.0, min_open=False, max_open=True), default=0.95,
                         show_default=True, help=f"Level of {confidence_of}."),
            click.option("--resamples", type=click.IntRange(min=MIN_RESAMPLES, max=MAX_RESAMPLES),
                         default=DEFAULT_RESAMPLES, show_default=True,
                         help=f"Bootstrap resamples per {resamples_per} ({MIN_RESAMPLES}..{MAX_RESAMPLES})."),
            click.option("--bootstrap-seed", type=BOOTSTRAP_SEED, default=DEFAULT_SEED, show_default=True,
                         help="Seed of the bootstrap (the same seed gives the same intervals)."),
        )):
            f = option(f)
        return f
    return decorate


def out_option(help_text: str = "Folder for tables, plots, the report, models and generated scenes") -> OptionDecorator:
    return click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=None,
                        help=f"{help_text} (default: {defaults.OUT_RULE}).")


def data_root_option() -> OptionDecorator:
    return click.option("--data-root", type=click.Path(file_okay=False, path_type=Path), default=None,
                        help=f"Root of prepared datasets (default: ${defaults.DATA_ENV} or "
                             f"{defaults.DEFAULT_DATA_ROOT.as_posix()}).")


def json_option(help_text: str = "Print one JSON document on stdout.") -> OptionDecorator:
    return click.option("--json", "as_json", is_flag=True, help=help_text)


def device_option(help_text: str = f"cpu, cuda, cuda:N (default: ${defaults.DEVICE_ENV} or auto).") -> OptionDecorator:
    return click.option("--device", default=None, help=help_text)


def existing_store(store: Path | None) -> Path:
    """The store a read-only command reads: it must exist (one line naming it otherwise)."""

    path = defaults.store_path(store)
    if not path.is_file():
        raise DataError(path, missing_reason(path, "results database not found"))
    if path.stat().st_size == 0:  # opening it would write a schema into a file that is no store
        raise DataError(path, "empty file, not a results database (`scrbench run --store FILE` makes one)")
    return path


# -- vocabulary shared by every command ---------------------------------------------------------------


#: A comma-list part that is one more ``FIELD=VALUE`` of the value before it (a synthetic scene's
#: options, ``synthetic:outdoor:0:n_mapping=24,n_query=12``), not a value of its own.
_OPTION_PART = re.compile(r"[A-Za-z_]\w*=[^:/\\]*")


def _has_spec_options(value: str) -> bool:
    """Whether ``value`` is a spec with ``:FIELD=VALUE`` options (``synthetic:indoor:0:n_query=60``),
    whose next ``FIELD=VALUE`` part continues it. A bare ``FIELD=VALUE`` (``--set epochs=5``) has no
    ``:`` before its ``=``, so ``--set a=1,b=2`` stays two values."""
    name, sep, _ = value.partition("=")
    return bool(sep) and ":" in name


def split_values(values: tuple[str, ...] | list[str] | str | None) -> tuple[str, ...]:
    """Repeated flags and comma lists alike: ``("egfs,egfs-dual", "ace")`` -> ``("egfs", "egfs-dual", "ace")``
    (order kept, duplicates dropped, blanks ignored). A ``FIELD=VALUE`` part after a value that has
    options stays with it: ``synthetic:outdoor:0:n_mapping=24,n_query=12,synthetic:indoor`` is two scenes."""
    if values is None:
        return ()
    if isinstance(values, str):
        values = (values,)
    out: list[str] = []
    for value in values:
        parts: list[str] = []
        for part in str(value).split(","):
            part = part.strip()
            if parts and _OPTION_PART.fullmatch(part) and _has_spec_options(parts[-1]):
                parts[-1] = f"{parts[-1]},{part}"
            elif part:
                parts.append(part)
        out.extend(p for p in parts if p not in out)
    return tuple(out)


def multi_option(*decls: str, help: str, choices: list[str] | tuple[str, ...] | None = None,
                 normalize: Callable[[str], str] | None = None, metavar: str | None = None,
                 **kwargs: Any) -> OptionDecorator:
    """A multi-value option that takes repeated flags and comma lists (``--methods a,b --methods c``).
    ``choices`` are checked after splitting (with ``normalize`` applied to each value first, e.g. to
    accept both spellings of a name); the callback hands the command a tuple of values."""

    def callback(ctx: click.Context, param: click.Parameter, value: tuple[str, ...]) -> tuple[str, ...]:
        values = split_values(value)
        if normalize is not None:
            values = tuple(dict.fromkeys(normalize(v) for v in values))
        if choices is not None:
            bad = [v for v in values if v not in choices]
            if bad:
                raise click.BadParameter(f"unknown {', '.join(map(repr, bad))}; choose from {', '.join(choices)}",
                                         ctx=ctx, param=param)
        return values

    return click.option(*decls, multiple=True, callback=callback, metavar=metavar or "A[,B...]",
                        help=f"{help}. Repeat the option or separate values with commas.", **kwargs)


def _set_quiet(ctx: click.Context, param: click.Parameter, value: bool) -> bool:
    if value:
        set_quiet(True)
    return value


def with_quiet(command: click.Command) -> click.Command:
    """``command`` with ``--quiet/-q`` among its options (added once, where it has none): every
    command takes it after its name as well as before (``scrbench score -q``, ``scrbench -q score``)."""
    if not any(p.name == "quiet" for p in command.params):
        quiet_option()(command)
    return command


def quiet_option() -> OptionDecorator:
    """``--quiet``: no progress bars or progress lines (also ``scrbench --quiet CMD`` and $SCRBENCH_QUIET)."""
    return click.option("--quiet", "-q", is_flag=True, expose_value=False, is_eager=True, callback=_set_quiet,
                        help=f"No progress bars or progress lines (also: scrbench --quiet, ${defaults.QUIET_ENV}=1).")


def emit_json(payload: Any) -> None:
    """The one JSON document a ``--json`` command prints on stdout (NaN and infinities as null)."""
    from scrbench.jsonsafe import json_document  # lazy: loads NumPy, which a text listing (`runs`) never needs

    click.echo(json.dumps(json_document(payload), default=str))


def wrote(paths, as_json: bool = False) -> None:
    """Written files are messages (stderr), one ``wrote PATH`` line each; with ``--json`` the command
    prints them inside its JSON document instead."""
    if as_json:
        return
    for path in paths:
        click.echo(f"wrote {path}", err=True)


def selection_options() -> OptionDecorator:
    """``--methods`` and ``--scenes`` of the commands that show stored runs (``tables``, ``report``):
    only those methods' rows and those scenes."""

    def decorate(f: FC) -> FC:
        f = multi_option("--scenes", "scenes", metavar="SCENE",
                         help="Only these scenes (stored names or scene specs: synthetic:indoor, a folder, ...)")(f)
        return multi_option("--methods", "methods", metavar="METHOD",
                            help="Only these methods' rows (averages, marks and times over the rows shown)")(f)

    return decorate


def run_selection(db, methods: tuple[str, ...], scenes: tuple[str, ...]):
    """The ``tables.build.RunSelection`` of ``--methods`` and ``--scenes`` on the open store ``db``:
    scene specs mapped to the names the store shows (``execution.scenes.stored_scene_names``); a
    method or scene the store holds no run of is an error naming the ones it holds."""
    # lazy: loads pandas ~1.3 s (cold); not every command that uses this module needs it
    from scrbench.benchmark.execution.scenes import stored_scene_names
    from scrbench.benchmark.presentation.tables.build import RunSelection

    if not methods and not scenes:
        return RunSelection()
    runs = db.runs(status="done")
    stored = {"method": sorted(set(runs["method"])), "scene": sorted(set(runs["scene"]))}
    names = stored_scene_names(scenes, known=stored["scene"]) if scenes else []
    for kind, asked in (("method", methods), ("scene", names)):
        unknown = [n for n in asked if n not in stored[kind]]
        if unknown:
            raise DataError(Path(db.path), f"no done run of {kind} {', '.join(unknown)} "
                                           f"(the store holds: {', '.join(stored[kind]) or 'none'})")
    return RunSelection(tuple(methods), tuple(names))
