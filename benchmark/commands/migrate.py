"""``scrbench migrate STORE``: bring a results database written by an older scrbench to today's schema.

The commands that only read a store never migrate it (a team may share one store across versions, and
a migrated store cannot be read by the version before); this command is the one explicit step, and it
keeps a backup of the store as it was beside it (``store.migrate_store``)."""

from __future__ import annotations

from pathlib import Path

import click

from scrbench.benchmark.commands.options import emit_json, json_option


@click.command()
@click.argument("store", type=click.Path(dir_okay=False, path_type=Path))
@json_option()
def migrate(store: Path, as_json: bool) -> None:
    """Migrate STORE to this scrbench's schema, keeping a backup of it beside it."""
    from scrbench.benchmark.results.store import migrate_store

    done = migrate_store(store)
    if as_json:
        emit_json({"store": str(done.path), "from_version": done.from_version, "to_version": done.to_version,
                   "backup": None if done.backup is None else str(done.backup), "changes": list(done.changes)})
        return
    if done.backup is None:
        click.echo(f"{done.path}: schema version {done.to_version} is this scrbench's; nothing to migrate", err=True)
        return
    click.echo(f"{done.path}: migrated from schema version {done.from_version} to {done.to_version}; the store as it "
               f"was is kept in {done.backup}", err=True)
    for change in done.changes:
        click.echo(f"  {change}", err=True)
