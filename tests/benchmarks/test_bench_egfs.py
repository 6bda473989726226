"""Cost of EGFS's mask step, against the training it interleaves with (``cpu`` profile).

- segments expansion of one 320 x 240 synthetic image, segmentation not cached: target well under 1 s,
  met as a speed floor against the calibration matmul (``SEGMENTS_FLOOR``: CPU seconds, interleaved;
  no seconds are asserted, CI runs on a busy machine).
- mask generation for every mapping image of the synthetic outdoor scene (error maps under the GT
  pose, segments expansion, confidence refinement) vs one round (``egfs_round_epochs`` epochs) of
  training on the full buffer: target <= 25 %. Both are measured in the same run, on the same
  (noisy, shared) cores; wall and CPU-time ratios are printed and stored in the extra_info. The
  masked buffer refill that follows is timed too (it is not part of mask generation, but it is
  EGFS's larger cost when masks keep few cells: fewer samples per augmented view).
Run: ``pytest -m benchmark --benchmark-enable tests/benchmarks/test_bench_egfs.py -s``.
"""

from __future__ import annotations

import time
from functools import partial

import numpy as np
import pytest
import torch

from scrbench.benchmark.perf.calibration import speed_vs_reference
from scrbench.benchmark.perf.targets import Target
from scrbench.benchmark.perf.timing import timed
from scrbench.datasets import synthetic
from scrbench.datasets.images import load_rgb
from scrbench.methods.common.buffer import fill_buffer
from scrbench.methods.common.images import load_frame_image
from scrbench.methods.common.trainer import HeadTrainer
from scrbench.methods.egfs import create_egfs
from scrbench.methods.egfs.confidence import egfs_loss
from scrbench.methods.egfs.expanders import create_expander
from scrbench.methods.egfs.masks import select_prompts
from scrbench.methods.profiles import get_profile

pytestmark = pytest.mark.benchmark
CPU = get_profile("cpu")
#: Segments expansion at least this fast against the calibration matmul (reference CPU s / expansion CPU s):
#: about half the lowest ratio measured at load 16 and at load 30 (0.48-0.53, docs/performance.md).
SEGMENTS_FLOOR = Target("segments_vs_reference_ratio", ">=", 0.24, "segments expansion against the calibration matmul")
#: Mask generation at most this fraction of one round's training (wall time).
MASKS_VS_ROUND = Target("masks_vs_round_training", "<=", 0.25, "mask generation as a fraction of a round's training")


@pytest.fixture(scope="module")
def outdoor(tmp_path_factory):
    from scrbench.datasets.loader import load_scene

    root = tmp_path_factory.mktemp("bench") / "outdoor"
    synthetic.generate_scene("outdoor", root, seed=0, config=synthetic.SyntheticConfig(), progress=False)
    return load_scene(root)


def test_segments_expansion_per_image(benchmark, outdoor, speed_targets):
    torch.set_num_threads(2)
    image = load_rgb(outdoor.mapping[len(outdoor.mapping) // 2].image)
    cells = np.stack(np.meshgrid(np.arange(40) * 8 + 4, np.arange(30) * 8 + 4), -1).astype(np.float32)
    errors = np.random.default_rng(0).random((30, 40))
    prompts = select_prompts(errors, cells, 0.10, image.shape[:2])
    expander = create_expander("segments")

    def expand():
        expander.clear_cache()  # the cost of a first sight of the image (later rounds hit the cache)
        return expander.expand(image, prompts)

    mask = benchmark.pedantic(expand, rounds=5, iterations=1, warmup_rounds=1)
    assert mask.shape == image.shape[:2] and mask.any()
    _, vs_reference = speed_vs_reference(lambda: timed(expand), 5)
    benchmark.extra_info["segments_vs_reference_ratio"] = vs_reference
    print(f"\nsegments expansion at {image.shape[1]}x{image.shape[0]}: mean {benchmark.stats['mean'] * 1e3:.0f} ms, "
          f"{vs_reference:.2f} x the calibration loop's speed")
    speed_targets({SEGMENTS_FLOOR.figure: vs_reference}, SEGMENTS_FLOOR)


@pytest.mark.slow  # a full cpu-profile round of training: minutes; `tox -e bench-full` runs it
def test_mask_generation_vs_round_training(benchmark, outdoor, speed_targets):
    torch.set_num_threads(2)
    method = create_egfs(CPU)
    frames = outdoor.mapping
    images = [load_frame_image(f, CPU.image_height) for f in frames]
    backbone = method.backbone()
    t0 = time.perf_counter()
    buffer = fill_buffer(frames, backbone, CPU, method.device, 0, progress=False, images=images)
    fill_whole = time.perf_counter() - t0
    head = method.new_head(frames)
    trainer = HeadTrainer(head, CPU, CPU.egfs_epochs, CPU.buffer_size, method.device, 0,
                          loss_fn=partial(egfs_loss, alpha=CPU.egfs_alpha))
    cpu0 = time.process_time()
    train = trainer.train_epochs(buffer, CPU.egfs_round_epochs, progress=False)
    train_cpu = time.process_time() - cpu0

    result = {}

    def masks():
        result["masks"], result["info"] = method.mask_round(frames, images, head)

    benchmark.pedantic(masks, rounds=1, iterations=1)
    info = result["info"]
    mask_seconds = info["error_maps_seconds"] + info["expand_seconds"] + info["refine_seconds"]
    t0 = time.perf_counter()
    masked = fill_buffer(frames, backbone, CPU, method.device, 1, masks=result["masks"], progress=False,
                         images=images)
    fill_masked = time.perf_counter() - t0
    ratio = mask_seconds / train["seconds"]
    cpu_ratio = info["cpu_seconds"] / train_cpu
    benchmark.extra_info.update(
        round_train_s=train["seconds"], mask_s=mask_seconds, ratio=ratio, round_train_cpu_s=train_cpu,
        mask_cpu_s=info["cpu_seconds"], cpu_ratio=cpu_ratio,
        error_maps_s=info["error_maps_seconds"], expand_s=info["expand_seconds"],
        refine_s=info["refine_seconds"], fill_whole_s=fill_whole, fill_masked_s=fill_masked,
        kept_fraction=info["kept_fraction"], frames=len(frames))
    print(f"\nround training {train['seconds']:.1f} s ({train['iterations']} it); masks {mask_seconds:.1f} s "
          f"(error maps {info['error_maps_seconds']:.1f}, segments {info['expand_seconds']:.1f}, "
          f"refine {info['refine_seconds']:.2f}) for {len(frames)} images = {ratio:.0%} of the round "
          f"(CPU time: {info['cpu_seconds']:.1f} s / {train_cpu:.1f} s = {cpu_ratio:.0%}); "
          f"buffer fill whole {fill_whole:.1f} s, masked ({info['kept_fraction']:.0%} kept) {fill_masked:.1f} s "
          f"({len(masked)} features)")
    # Wall time is the target's measure; on shared cores (other processes running) the CPU-time ratio
    # is printed next to it because it moves less with the load.
    speed_targets({MASKS_VS_ROUND.figure: ratio}, MASKS_VS_ROUND)

