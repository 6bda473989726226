"""Shared fixtures. The real-image sequence lives outside the repository (../shared/data/kitti_seq1,
KITTI, CC BY-NC-SA); tests that need it are skipped with a reason when it is absent."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
KITTI = Path(os.environ.get("SCRBENCH_KITTI", REPO.parent / "shared" / "data" / "kitti_seq1"))


@pytest.fixture(scope="session")
def kitti_path() -> Path:
    if not (KITTI / "train").is_dir():
        pytest.skip(f"real-image sequence not found at {KITTI} (set SCRBENCH_KITTI to its path)")
    return KITTI
