"""Running jobs: a suite's scenes, the runner that maps and localizes them, the executors and the
process pool it runs them on, CPU counts, signals and the fault points the reliability tests use."""
