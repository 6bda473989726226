"""How many CPUs this process may really use: its affinity mask, capped by its cgroup's CPU quota.

``os.cpu_count()`` counts the machine's CPUs. A container (docker ``--cpus``, Kubernetes limits,
systemd ``CPUQuota``) usually sees all of them but may only use its quota; a pool sized by
``os.cpu_count()`` there runs more workers than it has CPU time for, and every worker is throttled.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

CGROUP_ROOT = Path("/sys/fs/cgroup")
PROC_CGROUP = Path("/proc/self/cgroup")


def affinity_cpus() -> int:
    """CPUs in this process's affinity mask (``taskset``, cpusets), or the machine's count where the
    platform has no affinity call."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def _read(path: Path) -> str | None:
    try:
        return path.read_text().strip()
    except OSError:
        return None


def _ancestors(root: Path, cgroup: str) -> list[Path]:
    """``root/cgroup`` and every folder above it up to ``root``: a quota set on a parent applies too.
    Inside a container the recorded path may not exist under the mount (its root is the container's
    own cgroup); the walk then still reaches ``root``."""
    parts = [p for p in cgroup.strip().split("/") if p and p != ".."]
    return [root.joinpath(*parts[:i]) for i in range(len(parts), -1, -1)]


def _v2_limit(root: Path, cgroup: str) -> float | None:
    limits = []
    for folder in _ancestors(root, cgroup):
        text = _read(folder / "cpu.max")  # "max 100000" (no limit) or "50000 100000" (half a CPU)
        if not text:
            continue
        fields = text.split()
        if len(fields) >= 2 and fields[0] != "max":
            try:
                quota, period = int(fields[0]), int(fields[1])
            except ValueError:
                continue
            if quota > 0 and period > 0:
                limits.append(quota / period)
    return min(limits) if limits else None


def _v1_limit(root: Path, cgroup: str) -> float | None:
    limits = []
    for mount in ("cpu", "cpu,cpuacct", "cpuacct,cpu"):
        for folder in _ancestors(root / mount, cgroup):
            quota, period = _read(folder / "cpu.cfs_quota_us"), _read(folder / "cpu.cfs_period_us")
            try:
                q, p = int(quota or ""), int(period or "")
            except ValueError:
                continue
            if q > 0 and p > 0:  # -1: no quota
                limits.append(q / p)
    return min(limits) if limits else None


def cgroup_cpu_limit(cgroup_root: Path = CGROUP_ROOT, proc_cgroup: Path = PROC_CGROUP) -> float | None:
    """The CPU quota of this process's cgroup in CPUs (1.5 = one and a half), or None when there is
    none (or no cgroup file system). Reads cgroup v2 (``cpu.max``) and v1 (``cpu.cfs_quota_us`` /
    ``cpu.cfs_period_us``); a hybrid system may have both, and the smaller limit wins."""
    text = _read(proc_cgroup) or ""
    limits = []
    for line in text.splitlines():
        hierarchy, _, rest = line.partition(":")
        controllers, _, path = rest.partition(":")
        if hierarchy == "0" and controllers == "":
            limits.append(_v2_limit(cgroup_root, path))
        elif "cpu" in controllers.split(","):
            limits.append(_v1_limit(cgroup_root, path))
    found = [limit for limit in limits if limit is not None]
    return min(found) if found else None


def usable_cpus(cgroup_root: Path = CGROUP_ROOT, proc_cgroup: Path = PROC_CGROUP) -> int:
    """The affinity mask's CPUs, capped by the cgroup quota rounded up: single-threaded workers on a
    quota of 1.5 CPUs share the 1.5 between two of them, where one would leave half a CPU unused."""
    cpus = affinity_cpus()
    limit = cgroup_cpu_limit(cgroup_root, proc_cgroup)
    if limit is not None:
        cpus = min(cpus, max(1, math.ceil(limit - 1e-9)))
    return cpus
