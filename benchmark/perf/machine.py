"""What the figures were measured on: the CPU (read once from /proc/cpuinfo), its theoretical peaks,
the thread count, torch and the load.

Theoretical peaks ("distance to the limit") come from the CPU's flags and nominal clock, per core:
AVX-512 = 2 FMA ports x 16 fp32 lanes x 2 FLOP per cycle, AVX2 = 2 x 8 x 2, AMX = 1024 bf16 FLOP
per cycle (a 16x16x32 tile product every 16 cycles), AVX-512 BF16 = two bf16 products per fp32 lane.
Turbo and AVX-512 down-clocking are ignored, so the real limit can sit either side of it.
"""

from __future__ import annotations

import contextlib
import functools
import os
import platform
from pathlib import Path
from typing import TYPE_CHECKING

from scrbench.benchmark.perf.timing import set_threads

if TYPE_CHECKING:
    import torch

CPUINFO = Path("/proc/cpuinfo")


@functools.lru_cache(maxsize=1)
def cpu_info() -> dict[str, str]:
    """The first processor's ``key: value`` lines of /proc/cpuinfo (empty where there is none, e.g.
    off Linux). Parsed once: every probe reads this dict."""
    info: dict[str, str] = {}
    try:
        text = CPUINFO.read_text()
    except OSError:
        return info
    for line in text.splitlines():
        if not line.strip():
            if info:
                break  # the end of the first processor's block: the others repeat it
            continue
        key, sep, value = line.partition(":")
        if sep:
            info.setdefault(key.strip(), value.strip())
    return info


def cpu_model() -> str:
    return cpu_info().get("model name") or platform.processor() or "unknown"


def cpu_flags() -> set[str]:
    return set(cpu_info().get("flags", "").split())


def cpu_mhz() -> float | None:
    try:
        return float(cpu_info()["cpu MHz"])
    except (KeyError, ValueError):
        return None


def theoretical_peaks(cores: int) -> dict[str, float]:
    """FLOP/s from flags x clock x cores (nominal clock; turbo and AVX-512 down-clocking ignored)."""
    mhz, flags = cpu_mhz(), cpu_flags()
    if not mhz:
        return {}
    hz = mhz * 1e6 * cores
    if "avx512f" in flags:
        fp32 = 2 * 16 * 2  # 2 FMA ports x 16 lanes x (mul + add)
    elif "avx2" in flags:
        fp32 = 2 * 8 * 2
    else:
        fp32 = 4 * 2
    out = {"theory_fp32_flops_per_s": hz * fp32}
    if "amx_bf16" in flags:
        out["theory_bf16_flops_per_s"] = hz * 1024
    elif "avx512_bf16" in flags:
        out["theory_bf16_flops_per_s"] = hz * 2 * fp32  # vdpbf16ps: two bf16 products per fp32 lane
    return out


def machine_info(device: torch.device, threads: int | None = None) -> dict[str, object]:
    """Sets the torch thread count (``threads``, or the usable cores) and describes the machine."""
    # lazy: loads torch ~6 s, cv2 ~0.4 s (cold); not every user of this module needs it
    import torch

    from scrbench.methods.common.trainer import cpu_has_bf16

    cores = set_threads(threads)
    info: dict[str, object] = {"device": str(device), "host": platform.node() or "machine", "cpu": cpu_model(),
                               "threads": cores, "torch": torch.__version__, "cpu_bf16": cpu_has_bf16()}
    if device.type == "cuda":
        info["gpu"] = torch.cuda.get_device_name(device)
    with contextlib.suppress(OSError):
        info["load_avg_1min"] = os.getloadavg()[0]
    return info


#: The CPU flags that decide which kernels torch runs, and so the last bits of a trained model.
NUMERICS_FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile")


def machine_kind(device: object = "cpu", bf16_wanted: bool = True) -> dict[str, object]:
    """What decides a run's numerics (``runs.extra["machine"]["kind"]``; compare's "identical" is
    expected only between runs of one kind): the CPU model, the flags of ``NUMERICS_FLAGS`` it has,
    whether training took the bf16 path (a profile that asks for it, ``bf16_wanted``, on a CPU with
    bf16 matrix units and a CPU device), torch's thread count and version, the device, and the cores
    (the load average is read per core). Cheap: no calibration, torch already loaded by the run."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch

    from scrbench.methods.common.trainer import cpu_has_bf16

    flags = cpu_flags()
    on_cpu = str(device).startswith("cpu")
    return {"cpu": cpu_model(), "isa": [f for f in NUMERICS_FLAGS if f in flags],
            "bf16": bool(on_cpu and bf16_wanted and cpu_has_bf16()), "threads": int(torch.get_num_threads()),
            "torch": str(torch.__version__), "device": str(device), "cores": os.cpu_count() or 1}
