"""Registers the built-in steps in run order: ``peak`` first (the backbones and the trainer read its
figures), ``memory`` last (its child process maps a scene, the longest and least repeatable step)."""

from __future__ import annotations

from scrbench.benchmark.perf.steps import (
    backbones,
    fill,
    localize,
    masks,
    memory,
    peak,
    pose,
    register_step,
    scoring,
    store,
    tables,
    trainer,
)

for _module in (peak, backbones, fill, trainer, masks, pose, localize, scoring, tables, store, memory):
    register_step(_module.STEP)
