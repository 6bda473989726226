"""Every default location and environment variable of scrbench, in one place.

Commands, help texts and the README take their defaults from here, so a default is stated once and
the help can never name another file than the one written. Paths are relative to the working
directory unless an environment variable or option gives another.
"""

from __future__ import annotations

import os
from pathlib import Path

#: The results database (SQLite) when ``--store`` is not given.
STORE_ENV = "SCRBENCH_STORE"
DEFAULT_STORE = Path("results") / "scrbench.sqlite"
#: Where a store's tables, plots, report, models and generated scenes go when ``--out`` is not given:
#: a folder beside the store named after it (``results/scrbench.sqlite`` -> ``results/scrbench/``), so
#: two stores never write over each other's outputs.
OUT_RULE = "beside the store, named after it: results/scrbench.sqlite -> results/scrbench/"
#: Root of the prepared (ACE-layout) datasets that suites name as ``cambridge/KingsCollege`` etc.
DATA_ENV = "SCRBENCH_DATA"
DEFAULT_DATA_ROOT = Path("data")
#: A mirror (scheme, host and optional path prefix) that replaces the host of every dataset URL.
MIRROR_ENV = "SCRBENCH_MIRROR"
#: The official ACE encoder weights (``ace_encoder_pretrained.pt``) for the ``ace`` backbone.
ACE_ENCODER_ENV = "SCRBENCH_ACE_ENCODER"
#: The SAM (EfficientViT-SAM or SAM) encoder and decoder ONNX files of the ``sam-onnx`` expander.
SAM_ENCODER_ENV = "SCRBENCH_SAM_ENCODER"
SAM_DECODER_ENV = "SCRBENCH_SAM_DECODER"
#: The device to run on: auto (CUDA when present), cpu, cuda, cuda:N.
DEVICE_ENV = "SCRBENCH_DEVICE"
#: The small real-image sequence the tests and benchmarks use when it is present.
KITTI_ENV = "SCRBENCH_KITTI"
#: Fault injection for the reliability tests (see ``scrbench.benchmark.execution.faults``).
FAULT_ENV = "SCRBENCH_FAULT"
FAULT_ONCE_ENV = "SCRBENCH_FAULT_ONCE"
#: Any value but empty/0/false silences every progress bar (what ``--quiet`` sets for worker processes too).
QUIET_ENV = "SCRBENCH_QUIET"
#: Seconds between two plain progress lines when stderr is not a terminal (see ``scrbench.progress``).
PROGRESS_SECONDS_ENV = "SCRBENCH_PROGRESS_SECONDS"


def _from_env(variable: str, default: Path) -> Path:
    value = os.environ.get(variable)
    return Path(value).expanduser() if value else default


def store_path(explicit: str | Path | None = None) -> Path:
    """``explicit``, else ``$SCRBENCH_STORE``, else ``results/scrbench.sqlite``."""
    return Path(explicit).expanduser() if explicit else _from_env(STORE_ENV, DEFAULT_STORE)


def data_root(explicit: str | Path | None = None) -> Path:
    """``explicit``, else ``$SCRBENCH_DATA``, else ``./data``."""
    return Path(explicit).expanduser() if explicit else _from_env(DATA_ENV, DEFAULT_DATA_ROOT)


def out_dir(explicit: str | Path | None = None, store: str | Path | None = None) -> Path:
    """``explicit``, else the folder that belongs to ``store`` (see ``OUT_RULE``)."""
    if explicit:
        return Path(explicit).expanduser()
    db = store_path(store)
    return db.parent / db.stem


def store_help() -> str:
    """The store default as help texts state it."""
    return f"${STORE_ENV} or {DEFAULT_STORE.as_posix()}"


def kitti_path() -> Path | None:
    """``$SCRBENCH_KITTI`` when set (the tests and benchmarks skip what needs it otherwise)."""
    value = os.environ.get(KITTI_ENV)
    return Path(value).expanduser() if value else None
