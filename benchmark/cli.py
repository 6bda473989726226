"""``scrbench`` command line. Each command lives in ``benchmark/commands/<name>.py`` and is imported
only when used, so ``scrbench --help`` stays fast and one command's heavy imports don't slow another.

Errors meant for users (``ScrbenchError``) print as one line on stderr with exit status 2; so do
usage errors (a bad option value) and, as a last resort, a file-system error no command anticipated
(a full disk, a read-only folder: the line names the file and the cause). ``--debug`` shows the
traceback instead.
"""

from __future__ import annotations

import importlib
import os
import sys

import click

from scrbench.benchmark.execution.signals import SIGINT_STATUS, interrupted_status
from scrbench.defaults import QUIET_ENV
from scrbench.errors import ScrbenchError, one_line
from scrbench.files import command_inputs, os_cause
from scrbench.progress import set_quiet
from scrbench.version import __version__

# command name -> ("module:attribute" under benchmark.commands, one-line help shown by --help)
COMMANDS: dict[str, tuple[str, str]] = {
    "check": ("check:check", "Read a scene, decode every image, print a summary."),
    "prepare": ("prepare:prepare", "Convert a raw dataset (Cambridge, Indoor6, 7-Scenes, 12-Scenes, COLMAP) to "
                                   "the ACE layout."),
    "download": ("download:download", "Download a dataset, prepare its scenes and check them."),
    "synth": ("synth:synth", "Generate a procedural synthetic scene in the ACE layout."),
    "score": ("score:score", "Score and store poses estimated elsewhere."),
    "tables": ("tables:tables", "Write the paper's tables (CSV + LaTeX) from the store."),
    "compare": ("compare:compare", "Compare two stores or runs; exit 1 on regressions."),
    "claims": ("claims:claims", "Judge the paper's findings (or a claims file) on a suite's runs, with CIs."),
    "export": ("export:export", "Export the per-query results of runs (CSV or Parquet)."),
    "history": ("history:history", "A figure over time and commits, with its CIs (table, PNG plot)."),
    "baseline": ("baseline:baseline", "Write or check a suite's committed baseline (the regression gate)."),
    "run": ("run:run", "Run a suite (default: the embedded demo)."),
    "demo": ("run:demo", "Run the embedded demo suite on synthetic scenes."),
    "methods": ("listing:methods", "List the registered methods (built-in and plugins)."),
    "suites": ("listing:suites", "List the built-in suites."),
    "runs": ("listing:runs", "List the runs held in the store."),
    "report": ("report:report", "Tables and plots for a stored run or suite."),
    "bench": ("bench:bench", "Benchmark the hot paths and store the figures."),
    "gpu-check": ("gpu_check:gpu_check", "The paper profile on one card: map and localize with ace and egfs, what it "
                                         "cost."),
    "semantic": ("semantic:semantic", "Reprojection error and inlier ratio per semantic label."),
    "migrate": ("migrate:migrate", "Migrate a results database to this version's schema, keeping a backup."),
}


class LazyGroup(click.Group):
    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        # lazy: the options load numpy (~0.3 s, the JSON conversion), which `scrbench --version` and --help skip
        from scrbench.benchmark.commands.options import with_quiet

        module, attr = COMMANDS[name][0].split(":")
        return with_quiet(getattr(importlib.import_module(f"scrbench.benchmark.commands.{module}"), attr))

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, help_text) for name, (_, help_text) in sorted(COMMANDS.items())]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=LazyGroup, invoke_without_command=True)
@click.option("--debug", is_flag=True, help="Show tracebacks instead of one-line errors.")
@click.option("--quiet", "-q", is_flag=True,
              help=f"No progress bars or progress lines, in every command (as ${QUIET_ENV}=1).")
@click.version_option(__version__, "--version", "-V", prog_name="scrbench", message="%(prog)s %(version)s")
@click.pass_context
def cli(ctx: click.Context, debug: bool, quiet: bool) -> None:
    """Benchmark harness for scene coordinate regression visual localization.

    Conventions shared by every command (docs/cli.md): multi-value options take repeated flags or
    comma lists; results go to stdout (one JSON document with --json), messages (files written, runs
    stored, progress) to stderr; progress is a bar on a terminal and plain periodic lines otherwise."""
    ctx.ensure_object(dict)
    ctx.obj["debug"] = debug
    if quiet:
        set_quiet(True)
    if ctx.invoked_subcommand is None:
        # `scrbench` alone runs the embedded default, like `scrbench run`.
        ctx.invoke(LazyGroup.get_command(cli, ctx, "run"))  # type: ignore[arg-type]


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    quiet = os.environ.get(QUIET_ENV)  # --quiet sets it for this call (and its workers) only
    try:
        # Not in standalone mode, click returns the code of `exit_with` (commands/options.py) instead of raising it.
        with command_inputs():  # no output of the command may be written over what it reads
            status = cli.main(args=argv, prog_name="scrbench", standalone_mode=False)
    except ScrbenchError as exc:
        if debug:
            raise
        click.echo(f"error: {one_line(exc)}", err=True)
        return 2
    except click.exceptions.Exit as exc:
        return int(exc.exit_code or 0)
    except click.UsageError as exc:
        hint = f" (see: {exc.ctx.command_path} --help)" if exc.ctx is not None else ""
        click.echo(f"error: {one_line(exc.format_message())}{hint}", err=True)
        return exc.exit_code
    except click.ClickException as exc:
        click.echo(f"error: {one_line(exc.format_message())}", err=True)
        return exc.exit_code
    except OSError as exc:
        if debug:
            raise

        where = f"{exc.filename}: " if exc.filename else ""
        click.echo(f"error: {one_line(where)}{os_cause(exc)}", err=True)
        return 2
    except click.exceptions.Abort as exc:  # click turns a KeyboardInterrupt (SIGINT, SIGTERM) into Abort
        status, message = interrupted_status(exc.__cause__)
        click.echo("aborted" if status == SIGINT_STATUS else message, err=True)
        return status
    except KeyboardInterrupt as exc:
        status, message = interrupted_status(exc)
        click.echo(message, err=True)
        return status
    finally:
        if quiet is None:
            os.environ.pop(QUIET_ENV, None)
        else:
            os.environ[QUIET_ENV] = quiet
    return status if isinstance(status, int) else 0


if __name__ == "__main__":
    sys.exit(main())
