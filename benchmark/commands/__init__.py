"""One module per ``scrbench`` command (see ``benchmark.cli.COMMANDS``)."""
