"""The head trainer: AdamW with a one-cycle learning rate over epochs of random permutations.

Lean on purpose: one permutation per epoch on the training device, batches gathered by index with no
host round trip, the loss and valid fraction accumulated on the device and read back only when the
progress bar is refreshed. The schedule spans ``total_epochs``, so a caller can train in rounds
(EGFS refills the buffer between rounds) and the learning rate and clamp continue where they were.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from scrbench.core_seconds import timed_phase
from scrbench.errors import ScrbenchError
from scrbench.methods.common.buffer import Batch, TrainingBuffer, gather_batch
from scrbench.methods.common.geometry import reprojection_error
from scrbench.methods.common.losses import ace_loss, ace_terms, reprojection_tau, validity
from scrbench.methods.profiles import Profile
from scrbench.methods.regime import PROBE_ROWS, clamp_share
from scrbench.progress import progress_bar

#: How often (iterations) the progress bar reads the running loss back from the device.
PROGRESS_EVERY = 25


LossFn = Callable[[torch.nn.Module, Batch, float, Profile], tuple[Tensor, Tensor]]


def head_ace_loss(head: torch.nn.Module, batch: Batch, tau: float, profile: Profile) -> tuple[Tensor, Tensor]:
    return ace_loss(head(batch.features), batch, tau, profile)


def cpu_has_bf16() -> bool:
    """True on CPUs with bf16 matrix units (AVX512-BF16 or AMX), where bf16 autocast pays off."""
    try:
        return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())
    except AttributeError:  # older torch: no probe, stay in fp32
        return False


def iterations_per_epoch(buffer_size: int, batch_size: int) -> int:
    """Full batches per epoch (the last partial batch is dropped; the next permutation covers it)."""
    return max(1, int(buffer_size) // int(batch_size))


class TrainingDiverged(ScrbenchError):
    """The loss became NaN or infinite: the run is recorded as failed with this reason."""


class HeadTrainer:
    def __init__(self, head: torch.nn.Module, profile: Profile, total_epochs: int, buffer_size: int,
                 device: torch.device | str, seed: int = 0, loss_fn: LossFn = head_ace_loss,
                 bf16: bool | None = None):
        self.head = head
        self.profile = profile
        self.device = torch.device(device)
        self.loss_fn = loss_fn
        self.batch_size = min(int(profile.batch_size), max(1, int(buffer_size)))
        self.iterations_per_epoch = iterations_per_epoch(buffer_size, self.batch_size)
        self.total_iterations = max(1, int(total_epochs) * self.iterations_per_epoch)
        #: The reprojection clamp's schedule length, counted as ACE counts it: epochs * buffer // batch
        #: (25,000 at ``paper``), not the whole batches actually run (24,992: the last partial batch of
        #: each epoch is dropped), so the clamp ends just short of 1 px exactly as ACE's does.
        self.clamp_iterations = max(1, int(total_epochs) * max(1, int(buffer_size)) // self.batch_size)
        self.iteration = 0
        #: Optimiser steps actually taken (a grad scaler skips the steps whose gradients overflowed).
        self.optimizer_steps = 0
        self.optimizer = torch.optim.AdamW(head.parameters(), lr=profile.lr_start,
                                           weight_decay=profile.weight_decay)
        self.scheduler = torch.optim.lr_scheduler.OneCycleLR(
            self.optimizer, max_lr=profile.lr_max, total_steps=self.total_iterations,
            div_factor=profile.lr_max / profile.lr_start, cycle_momentum=False)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(int(seed))
        cuda = self.device.type == "cuda"
        if bf16 is None:
            bf16 = (not cuda) and profile.cpu_bf16 and cpu_has_bf16()
        self.bf16 = bool(bf16) and not cuda
        self.scaler = torch.amp.GradScaler("cuda") if cuda else None
        #: The regime's clamp shares (``probe_clamp``), taken at mid-training (``mid``: the step that
        #: reaches half the schedule, across EGFS's rounds too) and after the last step (``end``).
        self.clamp_probes: dict[str, dict[str, float]] = {}
        self._mid_iteration = max(1, self.total_iterations // 2)

    @property
    def precision(self) -> str:
        return "fp16" if self.scaler is not None else ("bf16" if self.bf16 else "fp32")

    def _autocast(self) -> contextlib.AbstractContextManager:
        if self.scaler is not None:
            return torch.autocast("cuda", dtype=torch.float16)
        if self.bf16:
            return torch.autocast("cpu", dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def step(self, batch: Batch) -> tuple[Tensor, Tensor]:
        """One optimisation step; returns the (device) loss and valid mask without syncing."""
        tau = reprojection_tau(self.iteration / self.clamp_iterations, self.profile)
        with self._autocast():
            loss, valid = self.loss_fn(self.head, batch, tau, self.profile)
        stepped = self._optimise(loss)
        # As ACE: the learning rate advances only after a real optimiser step, and never past the
        # schedule's last step (OneCycleLR raises beyond ``total_steps``).
        if stepped:
            self.optimizer_steps += 1
            if self.optimizer_steps < self.scheduler.total_steps:
                self.scheduler.step()
        self.iteration += 1
        return loss, valid

    def epoch_order(self, buffer: TrainingBuffer) -> Tensor:
        """The buffer rows of one epoch, in the order they are trained on: a fresh random permutation
        (ACE). A subclass may draw them otherwise (the README's plugin draws rows by their
        reprojection error); drawing from ``self.generator`` keeps one seed one model."""
        return torch.randperm(len(buffer), generator=self.generator, device=self.device)

    @torch.no_grad()
    def row_errors(self, buffer: TrainingBuffer, chunk: int = 65_536) -> Tensor:
        """Every buffer row's reprojection error (px, L1) under the head as it is now, through the
        loss's current tanh clamp (so it lies in [0, tau]); rows whose prediction is invalid (behind
        the camera, too far) count as the clamp itself, the hardest."""
        tau = reprojection_tau(self.iteration / self.total_iterations, self.profile)
        errors = []
        for start in range(0, len(buffer), chunk):
            batch = gather_batch(buffer, torch.arange(start, min(len(buffer), start + chunk), device=self.device))
            with self._autocast():
                coords = self.head(batch.features)
            clamped, _, valid = ace_terms(coords, batch, tau, self.profile)
            errors.append(torch.where(valid, clamped, torch.full_like(clamped, tau)))
        return torch.cat(errors) if errors else torch.zeros(0, device=self.device)

    @torch.no_grad()
    def probe_clamp(self, buffer: TrainingBuffer) -> dict[str, float]:
        """The share of buffer rows whose prediction is valid and reprojects within the loss's clamp as
        it is now (``methods.regime.clamp_share``), on every ``len // PROBE_ROWS``-th row: a fixed,
        deterministic subsample. It reads the head without a gradient and draws no random number, so
        training goes on exactly as it would have without it."""
        n = len(buffer)
        index = torch.arange(0, n, max(1, n // PROBE_ROWS), device=self.device)[:PROBE_ROWS]
        batch = gather_batch(buffer, index)
        tau = reprojection_tau(self.iteration / self.clamp_iterations, self.profile)
        with self._autocast():
            head: Any = self.head  # ACE's and EGFS's heads: trunk and coordinates; a plugin's: its forward
            coords = head.coordinates(head.trunk(batch.features)) if hasattr(head, "trunk") else head(batch.features)
        error, depth = reprojection_error(coords.float(), batch.world_to_cam, batch.K, batch.pixels)
        valid = validity(error, depth, self.profile)
        return {"share": clamp_share(error.cpu().numpy(), valid.cpu().numpy(), tau), "tau_px": tau,
                "valid": float(valid.float().mean().item()), "iteration": float(self.iteration),
                "rows": float(index.numel())}

    def _optimise(self, loss: Tensor) -> bool:
        """Backward and optimiser step; False when the grad scaler skipped the step (its gradients
        overflowed: the scaler then lowers its scale, which is how a skip is seen from outside)."""
        self.optimizer.zero_grad(set_to_none=True)
        if self.scaler is None:
            loss.backward()
            self.optimizer.step()
            return True
        scale = self.scaler.get_scale()
        self.scaler.scale(loss).backward()
        self.scaler.step(self.optimizer)
        self.scaler.update()
        return self.scaler.get_scale() >= scale

    @timed_phase("train")
    def train_epochs(self, buffer: TrainingBuffer, epochs: int, progress: bool = True) -> dict:
        """Train ``epochs`` epochs; returns the mean loss (and the last epoch's), valid fraction,
        iterations, seconds, it_per_s and the precision used."""
        n = len(buffer)
        if n == 0 or epochs <= 0:
            return {"loss": float("nan"), "final_loss": float("nan"), "valid_frac": 0.0, "iterations": 0,
                    "seconds": 0.0, "it_per_s": 0.0, "precision": self.precision}
        self.head.train()
        iters = min(self.iterations_per_epoch, max(1, n // self.batch_size))
        total = epochs * iters
        loss_sum = torch.zeros((), device=self.device)
        valid_sum = torch.zeros((), device=self.device)
        window_loss = torch.zeros((), device=self.device)
        window_valid = torch.zeros((), device=self.device)
        bar = progress_bar(total=total, desc="train", unit="it", disable=not progress, leave=False)
        start = time.perf_counter()
        done = 0
        for _ in range(epochs):
            epoch_loss = torch.zeros((), device=self.device)
            perm = self.epoch_order(buffer)
            for b in range(iters):
                batch = gather_batch(buffer, perm[b * self.batch_size:(b + 1) * self.batch_size])
                loss, valid = self.step(batch)
                if self.iteration == self._mid_iteration and "mid" not in self.clamp_probes:
                    self.clamp_probes["mid"] = self.probe_clamp(buffer)
                loss = loss.detach()
                frac = valid.float().mean()
                loss_sum += loss
                epoch_loss += loss
                valid_sum += frac
                window_loss += loss
                window_valid += frac
                done += 1
                if done % PROGRESS_EVERY == 0 or done == total:
                    # one host sync per window: the divergence check and the progress bar share it
                    k = done % PROGRESS_EVERY or PROGRESS_EVERY
                    window = window_loss.item() / k
                    if not math.isfinite(window):
                        bar.close()
                        raise TrainingDiverged(f"training diverged: non-finite loss ({window}) within "
                                               f"iterations {self.iteration - k + 1}-{self.iteration}")
                    if progress:
                        bar.set_postfix(loss=f"{window:.3g}", valid=f"{window_valid.item() / k:.2f}",
                                        refresh=False)
                        bar.update(k)
                    window_loss.zero_()
                    window_valid.zero_()
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        seconds = time.perf_counter() - start
        bar.close()
        self.clamp_probes["end"] = self.probe_clamp(buffer)  # the last call's is the end of training
        self.head.eval()
        done = max(done, 1)
        return {"loss": loss_sum.item() / done, "final_loss": epoch_loss.item() / max(iters, 1),
                "valid_frac": valid_sum.item() / done, "iterations": done,
                "seconds": seconds, "it_per_s": done / seconds if seconds > 0 else float("inf"),
                "precision": self.precision}
