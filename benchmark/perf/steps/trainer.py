"""The head trainer against a bare PyTorch loop doing the same optimisation steps, and against the
step's matrix products alone (``perf.matmuls``): GEMM efficiency and everything else, apart."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from scrbench.benchmark.perf.calibration import matmul_loop
from scrbench.benchmark.perf.fixtures import synthetic_buffer
from scrbench.benchmark.perf.steps.base import BenchStep
from scrbench.benchmark.perf.timing import interleaved_rounds, median_speed_ratio, sync
from scrbench.methods.profiles import get_profile

if TYPE_CHECKING:
    import torch

    from scrbench.benchmark.perf.sizes import BenchSize


#: The profile whose head and batch the step trains: the demo's (a 128-wide head, batch 2048), the
#: regime issue's budget (about 3,840 steps of it for one converged ACE head on a CPU).
TRAINER_PROFILE = "quick"


def bench_trainer(size: BenchSize, device: torch.device, peaks: dict[str, float] | None = None) -> dict[str, float]:
    """HeadTrainer.train_epochs against a bare loop (same head, batch size, loss, backward, AdamW
    step, precision; one pre-gathered batch, fixed tau, no schedule, no bookkeeping) and against the
    step's matrix products alone (``perf.matmuls``: the same forward and backward GEMMs, recorded from
    one real step, replayed on fresh tensors), interleaved. ``TRAINER_PROFILE``'s head on xfeat's
    64-dim features, in the precision the trainer picks (bf16 where the CPU has the units).

    FLOPs are the step's GEMMs as recorded (forward, and the backward's weight and input gradients:
    none for the first layers' inputs). The peak step's square matmul (``size.matmul_n``, the training
    precision) runs in the same rounds, so the trainer's and the GEMMs' FLOP/s are fractions of a peak
    that met the same load: how far the step's shapes are from the peak (``trainer_gemm_peak_fraction``)
    and how much of the step is not GEMM (``trainer_gemm_share``: GEMM seconds / trainer seconds).
    With ``peaks`` (the peak step's figures), the fraction of the theoretical peak too."""
    # lazy: loads torch ~6 s, cv2 ~0.4 s (cold); not every user of this module needs it
    import torch

    from scrbench.benchmark.perf.matmuls import matmul_flops, record_matmuls, replay_loop
    from scrbench.methods.common.buffer import gather_batch
    from scrbench.methods.common.heads import RegressionHead
    from scrbench.methods.common.losses import ace_loss
    from scrbench.methods.common.trainer import HeadTrainer

    profile = get_profile(TRAINER_PROFILE)
    dim, batch_size, steps = 64, size.trainer_batch or profile.batch_size, size.trainer_steps
    profile = profile.replace(batch_size=batch_size)
    buffer = synthetic_buffer(batch_size * steps, dim, device)
    batch = gather_batch(buffer, torch.arange(batch_size, device=device))

    def make() -> torch.nn.Module:
        torch.manual_seed(0)
        return RegressionHead(dim, profile.head_width, profile.head_blocks, torch.zeros(3)).to(device)

    precision = HeadTrainer(make(), profile, 1, len(buffer), device).precision
    use_bf16 = precision == "bf16"

    def autocast() -> torch.autocast:
        return torch.autocast(device.type, dtype=torch.bfloat16 if use_bf16 else torch.float16,
                              enabled=use_bf16 or precision == "fp16")

    def bare() -> float:
        head = make()
        opt = torch.optim.AdamW(head.parameters(), lr=1e-4, weight_decay=profile.weight_decay)
        scaler = torch.amp.GradScaler("cuda") if precision == "fp16" else None
        start = time.perf_counter()
        for _ in range(steps):
            with autocast():
                loss, _ = ace_loss(head(batch.features), batch, 10.0, profile)
            opt.zero_grad(set_to_none=True)
            if scaler is not None:
                scaler.scale(loss).backward()
                scaler.step(opt)
                scaler.update()
            else:
                loss.backward()
                opt.step()
        sync(device)
        return time.perf_counter() - start

    def trainer() -> float:
        t = HeadTrainer(make(), profile, 1, len(buffer), device)
        stats = t.train_epochs(buffer, 1, progress=False)
        if stats["iterations"] != steps:
            raise RuntimeError(f"trainer ran {stats['iterations']} iterations, expected {steps}")
        return stats["seconds"]

    def one_step() -> None:
        head = make()
        with autocast():
            loss, _ = ace_loss(head(batch.features), batch, 10.0, profile)
        loss.backward()

    calls = record_matmuls(one_step)
    flops_per_it = matmul_flops(calls)
    # The median of many short rounds' ratios: single 5-step rounds range 0.73-1.45 on 2 idle cores;
    # 24 of them gave 0.96-0.98 in three runs, where 5 gave 0.92-0.94 (the cpu head; quick and full run 12 now).
    # the square matmul of the peak step in the training precision, of about the rounds' FLOPs, in the same
    # rounds: the peak fractions are then ratios of loops that met the same load (a peak measured
    # minutes earlier on a busy machine can sit below the step's own GEMMs)
    dtype = torch.bfloat16 if use_bf16 else torch.float32
    square, reps = matmul_loop(size.matmul_n, device, dtype, flops=flops_per_it * steps)
    rounds = interleaved_rounds({"bare": bare, "trainer": trainer, "gemm": replay_loop(calls, device, steps),
                                 "peak": square}, size.trainer_rounds)
    square_flops = 2 * size.matmul_n**3 * reps
    trainer_ips, bare_ips = steps / min(rounds["trainer"]), steps / min(rounds["bare"])
    gemm_ips = steps / min(rounds["gemm"])
    out = {"trainer_it_per_s": trainer_ips, "trainer_bare_it_per_s": bare_ips,
           "trainer_vs_bare_ratio": median_speed_ratio(rounds, "trainer", "bare"),
           "trainer_gflop_per_it": flops_per_it / 1e9, "trainer_flops_per_s": trainer_ips * flops_per_it,
           "trainer_gemm_it_per_s": gemm_ips, "trainer_gemm_flops_per_s": gemm_ips * flops_per_it,
           "trainer_gemm_share": median_speed_ratio(rounds, "trainer", "gemm"),
           "trainer_gemm_calls_per_it": float(len(calls)), "trainer_batch": float(batch_size),
           "trainer_head_width": float(profile.head_width),
           "trainer_square_flops_per_s": square_flops / min(rounds["peak"]),
           # per round: (the loop's FLOP/s) / (the square matmul's FLOP/s), the median over rounds
           "trainer_peak_fraction": median_speed_ratio(rounds, "trainer", "peak") * flops_per_it * steps / square_flops,
           "trainer_gemm_peak_fraction": median_speed_ratio(rounds, "gemm", "peak") * flops_per_it * steps
           / square_flops}
    if peaks:
        key = "bf16" if use_bf16 else "fp32"
        theory = peaks.get(f"theory_{key}_flops_per_s")
        if theory:
            out["trainer_theory_fraction"] = out["trainer_flops_per_s"] / theory
    out["trainer_bf16"] = int(use_bf16)
    return out


STEP = BenchStep("trainer", bench_trainer, "HeadTrainer iterations/s against a bare PyTorch loop of the same steps "
                 "and against the step's GEMMs alone",
                 reads_peaks=True)
