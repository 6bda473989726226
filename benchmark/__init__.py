"""The harness: command line, suites, runner, scoring, results store, tables, plots, executors."""
