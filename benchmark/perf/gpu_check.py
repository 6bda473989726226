"""The ``paper`` profile on one card: map a generated scene with ``ace`` and ``egfs`` and say what it cost.

    scrbench gpu-check [--device cuda] [--scene synthetic:outdoor] [--record OUT] [--json] [--set FIELD=VALUE ...]

Prints, per method: mapping seconds, peak GPU memory (the 8M-feature buffer included), training
iterations per second, the precision the trainer used, localization milliseconds per query and the
median errors (scored by ``benchmark.scoring``, as every run is); and the card it ran on. The device
is CUDA when present (``--device`` chooses another). The backbone is ``xfeat`` unless ``--backbone``
says otherwise (the ACE encoder's weights are rarely at hand), the expander ``sam-onnx`` when
SCRBENCH_SAM_ENCODER / SCRBENCH_SAM_DECODER are set and ``segments`` otherwise; both are explicit
overrides of the profile, recorded in the printed provenance. Every other field is ``paper``'s unless
``--set FIELD=VALUE`` changes it (the CPU smoke test runs it at toy sizes that way).

*Why a command and not a benchmark step:* it needs a GPU and minutes, and it reports a handful of
figures a person reads once per card; each method's line is printed (and the JSON written) as soon
as that method is done, so a run stopped by a time limit still reports the methods that finished, and
a method predicted (from ACE's figures) to end past ``--budget-s`` is skipped with a line saying so.
"""

from __future__ import annotations

import inspect
import json
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

METHODS = ("ace", "egfs")


def card_description(device) -> dict[str, Any]:
    """The card (or CPU) the figures come from."""
    import torch

    info: dict[str, Any] = {"device": str(device), "torch": torch.__version__}
    if device.type == "cuda":
        props = torch.cuda.get_device_properties(device)
        info.update(card=props.name, memory_gib=round(props.total_memory / 2**30, 1),
                    capability=f"{props.major}.{props.minor}", cuda=torch.version.cuda)
    else:
        from scrbench.methods.device import describe_device

        info["card"] = describe_device(device)
    return info


def _train_figures(meta: dict[str, Any]) -> dict[str, Any]:
    """Iterations, training seconds, iterations per second and precision from a model's metadata
    (ACE: one training run; EGFS: its rounds)."""
    runs = [meta["train"]] if "train" in meta else [r["train"] for r in meta.get("rounds", [])]
    iterations = sum(int(r.get("iterations", 0)) for r in runs)
    seconds = sum(float(r.get("seconds", 0.0)) for r in runs)
    return {"iterations": iterations, "train_s": seconds,
            "it_per_s": iterations / seconds if seconds > 0 else float("nan"),
            "precision": ",".join(sorted({str(r.get("precision")) for r in runs})) or "-"}


def score(scene, estimates) -> dict[str, float]:
    """The run's summary as the runner scores it (``scoring``: one conversion of the estimates, one
    error formula, upper medians; a failed query counts as infinitely wrong)."""
    from scrbench.benchmark.scoring.records import QueryResults
    from scrbench.datasets.scene import stack_poses

    return QueryResults.from_estimates([f.id for f in scene.queries], stack_poses(scene.queries), estimates).summary()


def check_method(name: str, profile, scene, workdir: Path, device) -> dict[str, Any]:
    """Map and localize ``scene`` with one method; the figures of the check."""
    import torch

    from scrbench.methods.registry import check_method as check_files
    from scrbench.methods.registry import create_method

    cuda = device.type == "cuda"
    method = create_method(name, profile=profile, device=str(device))
    check_files(method)
    if cuda:
        torch.cuda.synchronize(device)
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats(device)
    quiet = {"progress": False} if "progress" in inspect.signature(method.map).parameters else {}
    start = time.perf_counter()
    model = method.map(scene, workdir / name, seed=0, **quiet)
    if cuda:
        torch.cuda.synchronize(device)
    mapping_s = time.perf_counter() - start
    peak = torch.cuda.max_memory_allocated(device) / 2**30 if cuda else float("nan")
    reserved = torch.cuda.max_memory_reserved(device) / 2**30 if cuda else float("nan")
    start = time.perf_counter()
    estimates = method.localize(model, scene.queries)
    localize_s = time.perf_counter() - start
    summary = score(scene, estimates)
    buffer = model.meta.get("buffer", {})
    return {
        "method": name, "mapping_s": mapping_s, "peak_gpu_gib": peak, "reserved_gpu_gib": reserved,
        **_train_figures(model.meta),
        "buffer_features": buffer.get("features", profile.buffer_size),
        "localize_ms_per_query": 1000.0 * localize_s / max(1, len(estimates)),
        "solver_ms_per_query": 1000.0 * float(np.mean([e.seconds for e in estimates])) if estimates else float("nan"),
        "median_t_cm": summary["median_t_cm"], "median_r_deg": summary["median_r_deg"], "queries": len(estimates),
        "provenance": method.provenance(),
    }


def predicted_seconds(name: str, done: Sequence[dict[str, Any]], profile) -> float:
    """What mapping ``name`` will take, from ACE's figures when ACE ran first (EGFS: its epochs over
    ACE's, and a buffer fill per round); 0 when there is nothing to go by."""
    ace = next((r for r in done if r["method"] == "ace"), None)
    if ace is None or name != "egfs":
        return 0.0
    fill_s = max(0.0, ace["mapping_s"] - ace["train_s"])
    egfs = profile.of("egfs")
    rounds = -(-egfs.epochs // egfs.round_epochs)
    return ace["train_s"] * egfs.epochs / profile.of("ace").epochs + fill_s * rounds


def format_row(row: dict[str, Any]) -> str:
    prov = row["provenance"]
    return (f"{row['method']:<6} mapping {row['mapping_s']:8.1f} s | peak GPU {row['peak_gpu_gib']:6.2f} GiB "
            f"(reserved {row['reserved_gpu_gib']:.2f}) | {row['iterations']} it at {row['it_per_s']:8.1f} it/s, "
            f"{row['precision']} | localize {row['localize_ms_per_query']:7.1f} ms/query "
            f"(solver+network {row['solver_ms_per_query']:.1f}) | median {row['median_t_cm']:.1f} cm / "
            f"{row['median_r_deg']:.2f} deg | backbone {prov.get('backbone')}, expander "
            f"{prov.get('expander') or '-'}, solver {prov.get('pose_solver')}")


def gpu_check(device: str | None = None, scene: str = "synthetic:outdoor", methods: Sequence[str] = METHODS,
              backbone: str = "xfeat", expander: str | None = None, settings: dict[str, Any] | None = None,
              work: Path | None = None, json_out: Path | None = None, budget_s: float = 540.0,
              echo: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the check (``device`` None: CUDA when present): each method's line through ``echo`` as it
    finishes (and ``json_out`` rewritten); returns the figures (card, profile, rows)."""
    from scrbench.benchmark.execution.scenes import resolve_scene
    from scrbench.datasets.loader import load_scene
    from scrbench.files import atomic_write_text, ensure_folder
    from scrbench.methods.device import resolve_device
    from scrbench.methods.egfs import sam_files_from_env
    from scrbench.methods.profiles import get_profile

    resolved = resolve_device(device)
    expander = expander or ("sam-onnx" if sam_files_from_env() else "segments")
    profile = get_profile("paper").override(backbone=backbone, mask_expander=expander, **(settings or {}))
    card = card_description(resolved)
    echo(f"card: {card['card']} ({', '.join(f'{k} {v}' for k, v in card.items() if k != 'card')})")
    egfs = profile.of("egfs")
    echo(f"profile {profile.name}: buffer {profile.buffer_size:,} features, batch {profile.batch_size}, "
         f"ACE {profile.of('ace').epochs} epochs, EGFS {egfs.epochs} in rounds of {egfs.round_epochs}, "
         f"{profile.image_height} px, overrides: {', '.join(profile.overrides)}")
    with tempfile.TemporaryDirectory(prefix="scrbench-gpu-check-") as tmp:
        folder = work or Path(tmp)
        start = time.perf_counter()
        loaded = load_scene(resolve_scene(scene, None, folder / "scenes"))
        echo(f"scene {loaded.name}: {len(loaded.mapping)} mapping, {len(loaded.queries)} query frames "
             f"({time.perf_counter() - start:.1f} s to load or generate)")
        rows: list[dict[str, Any]] = []
        figures = {"card": card, "profile": profile.name, "rows": rows}
        for name in methods:
            elapsed = time.perf_counter() - start
            need = predicted_seconds(name, rows, profile)
            if elapsed + need > budget_s:
                echo(f"{name:<6} skipped: {elapsed:.0f} s spent, about {need:.0f} s more needed "
                     f"(budget {budget_s:.0f} s, --budget-s)")
                continue
            rows.append(check_method(name, profile, loaded, folder / "models", resolved))
            echo(format_row(rows[-1]))
            if json_out is not None:
                ensure_folder(json_out.parent)
                atomic_write_text(json_out, json.dumps(figures, indent=1, default=str))
        echo(f"done in {time.perf_counter() - start:.1f} s")
    return figures
