import contextlib
import dataclasses
import math

import pytest
import torch
from helpers.methods import TinyBackbone
from helpers.profiles import TINY

from scrbench.methods.common.buffer import fill_buffer, gather_batch
from scrbench.methods.common.heads import RegressionHead
from scrbench.methods.common.losses import reprojection_tau
from scrbench.methods.common.trainer import HeadTrainer, cpu_has_bf16, iterations_per_epoch

PROFILE = TINY.replace(image_height=64, buffer_size=3000, samples_per_image=300, head_blocks=1)


@pytest.fixture(scope="module")
def buffer(wall_scene):
    scene = wall_scene
    return scene, fill_buffer(scene.mapping, TinyBackbone(), PROFILE, "cpu", seed=0, progress=False)


def make_head(scene, seed=0):
    torch.manual_seed(seed)
    mean = torch.tensor(scene.mapping_centers().mean(0), dtype=torch.float32)
    return RegressionHead(16, PROFILE.head_width, 1, mean)


def test_iterations_per_epoch_matches_paper():
    assert iterations_per_epoch(8_000_000, 5120) == 1562


def test_one_cycle_schedule_spans_total_epochs(buffer):
    scene, buf = buffer
    trainer = HeadTrainer(make_head(scene), PROFILE, total_epochs=4, buffer_size=len(buf), device="cpu")
    assert trainer.optimizer.param_groups[0]["lr"] == pytest.approx(2e-4)
    assert trainer.optimizer.param_groups[0]["weight_decay"] == 0.01
    lrs = []
    for _ in range(4):
        trainer.train_epochs(buf, 1, progress=False)
        lrs.append(trainer.optimizer.param_groups[0]["lr"])
    assert trainer.iteration == trainer.total_iterations == 4 * 6
    assert max(lrs) <= 5e-3 + 1e-12 and lrs[-1] < 1e-5  # rounds continue one schedule


def test_training_reduces_reprojection_loss(buffer):
    scene, buf = buffer
    trainer = HeadTrainer(make_head(scene), PROFILE, total_epochs=12, buffer_size=len(buf), device="cpu")
    first = trainer.train_epochs(buf, 2, progress=False)
    trainer.train_epochs(buf, 9, progress=False)
    last = trainer.train_epochs(buf, 1, progress=False)
    assert set(first) >= {"loss", "valid_frac", "iterations", "seconds", "it_per_s"}
    assert first["iterations"] == 12 and last["precision"] == "fp32"
    assert last["loss"] < 0.6 * first["loss"] and last["final_loss"] <= last["loss"] + 1e-9
    assert last["valid_frac"] > 0.95


def test_deterministic_on_cpu_with_a_seed(buffer):
    scene, buf = buffer
    runs = []
    for seed in (5, 5, 6):
        head = make_head(scene)
        HeadTrainer(head, PROFILE, 1, len(buf), "cpu", seed=seed).train_epochs(buf, 1, progress=False)
        runs.append(head.fc3.weight.detach().clone())
    assert torch.equal(runs[0], runs[1]) and not torch.equal(runs[0], runs[2])


def test_custom_loss_fn_receives_batches(buffer):
    scene, buf = buffer
    seen = []

    def loss_fn(head, batch, tau, profile):
        seen.append((batch.features.shape[0], tau, batch.index.max().item()))
        out = head(batch.features)
        return out.square().mean(), torch.ones(len(out), dtype=torch.bool)

    trainer = HeadTrainer(make_head(scene), PROFILE, 2, len(buf), "cpu", loss_fn=loss_fn)
    trainer.train_epochs(buf, 2, progress=False)
    assert len(seen) == 12 and all(b == 500 for b, _, _ in seen)
    # the clamp starts at 51 px at 480 px, scaled to the profile's height (methods.common.pixels)
    assert seen[0][1] == pytest.approx(51.0 * PROFILE.image_height / 480) and seen[-1][1] < seen[0][1]
    assert max(i for *_, i in seen) < len(buf)


def test_empty_buffer_trains_nothing(buffer):
    scene, buf = buffer
    empty = dataclasses.replace(buf, features=buf.features[:0], pixels=buf.pixels[:0], view=buf.view[:0])
    trainer = HeadTrainer(make_head(scene), PROFILE, 1, len(buf), "cpu")
    assert trainer.train_epochs(empty, 1, progress=False)["iterations"] == 0


def test_gather_batch_picks_rows_and_their_views(buffer):
    _, buf = buffer
    idx = torch.tensor([0, 5, len(buf) - 1])
    b = gather_batch(buf, idx)
    assert torch.equal(b.world_to_cam, buf.world_to_cam[buf.view[idx]])
    assert torch.equal(b.features, buf.features[idx])


@pytest.mark.skipif(not cpu_has_bf16(), reason="CPU has no bf16 matrix units")
def test_bf16_autocast_trains_too(buffer):
    scene, buf = buffer
    trainer = HeadTrainer(make_head(scene), PROFILE.replace(cpu_bf16=True), 6, len(buf), "cpu")
    assert trainer.precision == "bf16"
    first = trainer.train_epochs(buf, 1, progress=False)
    trainer.train_epochs(buf, 4, progress=False)
    last = trainer.train_epochs(buf, 1, progress=False)
    assert math.isfinite(last["loss"]) and last["loss"] < first["loss"]
    assert HeadTrainer(make_head(scene), PROFILE.replace(cpu_bf16=True), 1, len(buf), "cpu",
                       bf16=False).precision == "fp32"


class SkippingScaler:
    """A grad scaler that skips every second optimiser step, as a real one does after an overflow
    (it then halves its scale): the CPU build of torch has no fp16 path to produce real overflows."""

    def __init__(self):
        self.value, self.calls, self.skipped = 1024.0, 0, False

    def get_scale(self):
        return self.value

    def scale(self, loss):
        return loss

    def step(self, optimizer):
        self.calls += 1
        self.skipped = self.calls % 2 == 0
        if not self.skipped:
            optimizer.step()

    def update(self):
        if self.skipped:
            self.value /= 2


def test_scheduler_steps_only_after_real_optimiser_steps(buffer):
    scene, buf = buffer
    trainer = HeadTrainer(make_head(scene), PROFILE, total_epochs=4, buffer_size=len(buf), device="cpu")
    trainer.scaler = SkippingScaler()
    trainer._autocast = contextlib.nullcontext  # the scaler alone is under test, not CUDA's autocast
    lrs = []
    for b in range(6):
        trainer.step(gather_batch(buf, torch.arange(b * 500, (b + 1) * 500)))
        lrs.append(trainer.optimizer.param_groups[0]["lr"])
    assert trainer.iteration == 6 and trainer.optimizer_steps == 3
    assert trainer.scheduler.last_epoch == 3  # as ACE: a skipped step leaves the learning rate where it was
    assert lrs[1] == lrs[0] and lrs[3] == lrs[2] and lrs[2] > lrs[0]


def test_clamp_schedule_counts_aces_step_total(buffer):
    scene, buf = buffer
    taus = []

    def loss_fn(head, batch, tau, profile):
        taus.append(tau)
        out = head(batch.features)
        return out.square().mean(), torch.ones(len(out), dtype=torch.bool)

    # paper: 16 epochs of 8M features in batches of 5120 are 25,000 iterations by ACE's count
    # (epochs * buffer // batch), against 16 * 1562 = 24,992 whole batches run
    paper = HeadTrainer(make_head(scene), PROFILE.replace(batch_size=5120), 16, 8_000_000, "cpu")
    assert (paper.clamp_iterations, paper.total_iterations) == (25_000, 24_992)
    # a budget of 3300 in batches of 500: 6 whole batches per epoch, 12 in 2 epochs; ACE counts 13
    trainer = HeadTrainer(make_head(scene), PROFILE, 2, 3300, "cpu", loss_fn=loss_fn)
    assert (trainer.clamp_iterations, trainer.total_iterations) == (13, 12)
    trainer.train_epochs(buf, 2, progress=False)
    assert taus[-1] == pytest.approx(reprojection_tau(11 / 13, PROFILE))
