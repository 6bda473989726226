"""Plugin packages as pip installs them: a wheel built by hand (a zip with metadata; no build backend,
no network), installed with pip into a folder that subprocesses put on PYTHONPATH, so entry points
are discovered the way a user's install would be."""

from __future__ import annotations

import base64
import hashlib
import os
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path


def build_wheel(folder: Path, dist: str, modules: dict[str, str],
                entry_points: dict[str, dict[str, str]], version: str = "0.1.0") -> Path:
    """A pure-Python wheel of ``modules`` (file name -> source) declaring ``entry_points``
    (group -> name -> "module:attr")."""
    name = dist.replace("-", "_")
    info = f"{name}-{version}.dist-info"
    eps = "".join(f"[{group}]\n" + "".join(f"{k} = {v}\n" for k, v in entries.items())
                  for group, entries in entry_points.items())
    files = {
        **modules,
        f"{info}/METADATA": f"Metadata-Version: 2.1\nName: {dist}\nVersion: {version}\n",
        f"{info}/WHEEL": "Wheel-Version: 1.0\nGenerator: scrbench-tests\nRoot-Is-Purelib: true\nTag: py3-none-any\n",
        f"{info}/entry_points.txt": eps,
    }
    record = []
    for path, content in files.items():
        digest = base64.urlsafe_b64encode(hashlib.sha256(content.encode()).digest()).rstrip(b"=").decode()
        record.append(f"{path},sha256={digest},{len(content.encode())}")
    record.append(f"{info}/RECORD,,")
    files[f"{info}/RECORD"] = "\n".join(record) + "\n"
    wheel = folder / f"{name}-{version}-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w") as zf:
        for path, content in files.items():
            zf.writestr(path, content)
    return wheel


def install(wheel: Path, target: Path) -> dict[str, str]:
    """pip-install ``wheel`` into ``target``; the environment of a subprocess that sees it."""
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index",
                    "--target", str(target), str(wheel)], check=True)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(target), env.get("PYTHONPATH", "")])
    return env


def install_plugin(folder: Path, dist: str, modules: dict[str, str],
                   entry_points: dict[str, dict[str, str]]) -> dict[str, str]:
    """Build and pip-install the plugin into ``folder/site``; the environment a subprocess needs to
    find it (single-threaded, as the reliability tests run their subprocesses)."""
    env = install(build_wheel(folder, dist, modules, entry_points), folder / "site")
    env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    return env


#: Methods of ``SLEEPER_PLUGIN``: ``sleeper`` maps in ``SLEEPER_MAP_SECONDS`` (seeds below
#: ``SLEEPER_QUICK_SEEDS`` at once), first touching ``SLEEPER_STARTED/<scene>-<seed>-<pid>`` when that
#: is set, and answers each query with a mapping pose moved by a seed-drawn offset (so estimates depend
#: on the seed and can be compared); its model's meta records the worker's pid and thread settings.
SLEEPER_PLUGIN = textwrap.dedent('''
    """Test-only scrbench method: sleeps while mapping, records where and how it ran."""
    import os
    import time
    from dataclasses import dataclass

    import numpy as np

    from scrbench.benchmark.execution.faults import fault_point
    from scrbench.methods.base import Estimate, Method, Model


    @dataclass(frozen=True)
    class SleeperConfig:
        kind: str = "sleeper"


    def _threads():
        import cv2
        import torch

        return {"torch": torch.get_num_threads(), "interop": torch.get_num_interop_threads(),
                "cv2": cv2.getNumThreads(), "omp_env": os.environ.get("OMP_NUM_THREADS")}


    class Sleeper(Method):
        family = "toy"

        def map(self, scene, workdir, seed=0):
            started = os.environ.get("SLEEPER_STARTED")
            if started:  # the tests wait for this before they send a signal
                os.makedirs(started, exist_ok=True)
                open(os.path.join(started, f"{scene.name}-{seed}-{os.getpid()}"), "w").close()
            if seed >= int(os.environ.get("SLEEPER_QUICK_SEEDS", "0")):  # seeds below it map at once
                time.sleep(float(os.environ.get("SLEEPER_MAP_SECONDS", "0")))
            fault_point("sleeper:map")
            poses = np.stack([f.cam_to_world for f in scene.mapping])
            path = workdir / "poses.npy"
            np.save(path, poses)
            return Model([path], {"backbone": "none", "pid": os.getpid(), "threads": _threads()}, seed=seed)

        def localize(self, model, frames):
            poses = np.load(model.files[0])
            rng = np.random.default_rng(model.seed)
            out = []
            for i, frame in enumerate(frames):
                pose = poses[i % len(poses)].copy()
                pose[:3, 3] += rng.normal(0, 0.05, 3)
                out.append(Estimate(frame.id, pose, inliers=int(rng.integers(10, 100)), seconds=1e-3))
            return out


    def create(profile, device=None):
        return Sleeper("sleeper", SleeperConfig())
''')


def install_sleeper(folder: Path) -> Path:
    """``SLEEPER_PLUGIN`` built and pip-installed into ``folder``, which is returned (put it on sys.path
    and PYTHONPATH: spawned pool workers and ``scrbench run`` subprocesses then find ``sleeper``)."""
    folder.mkdir(parents=True, exist_ok=True)
    wheel = build_wheel(folder.parent, "scrbench-sleeper", {"scrbench_sleeper.py": SLEEPER_PLUGIN},
                        {"scrbench.methods": {"sleeper": "scrbench_sleeper:create"}})
    install(wheel, folder)
    return folder
