"""The matrix products of a piece of PyTorch work, recorded and replayed alone.

Why: a training step's time is its GEMMs plus everything else (elementwise work, the loss, the
optimiser, allocation, Python). Replaying the step's own GEMMs (the same ops, shapes, strides and
dtypes, forward and backward, on fresh tensors of the same layout) and nothing else splits the two:
the replay's speed against the measured matmul peak is the GEMM efficiency at those shapes, and the
step's time against the replay's is the share the GEMMs take (``steps.trainer``).

``record_matmuls`` sees the ops below autocast and autograd (a ``TorchDispatchMode``), so a bf16
autocast forward records bf16 products and the backward records the gradient products PyTorch
actually runs (no input gradient for the first layer, fp32 where autocast keeps fp32).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from scrbench.benchmark.perf.timing import sync

if TYPE_CHECKING:
    import torch


@dataclass(frozen=True)
class TensorSpec:
    """What a replay needs of a tensor argument: its shape, strides and dtype."""

    shape: tuple[int, ...]
    stride: tuple[int, ...]
    dtype: Any  # torch.dtype


@dataclass(frozen=True)
class MatmulCall:
    """One matrix product as it ran: the aten op and its arguments (tensors as ``TensorSpec``)."""

    op: Any  # torch._ops.OpOverload
    args: tuple[Any, ...]
    kwargs: tuple[tuple[str, Any], ...]


def _matmul_ops() -> frozenset[Any]:
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch

    aten = torch.ops.aten
    return frozenset({aten.mm.default, aten.addmm.default, aten.bmm.default, aten.baddbmm.default,
                      aten._addmm_activation.default})


def record_matmuls(work: Callable[[], object]) -> list[MatmulCall]:
    """Every matrix product ``work()`` runs (forward and backward), in order."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch
    from torch.utils._python_dispatch import TorchDispatchMode

    ops = _matmul_ops()

    def spec(value: Any) -> Any:
        if isinstance(value, torch.Tensor):
            return TensorSpec(tuple(value.shape), tuple(value.stride()), value.dtype)
        return value

    class Recorder(TorchDispatchMode):
        def __init__(self) -> None:
            super().__init__()
            self.calls: list[MatmulCall] = []

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            kwargs = kwargs or {}
            if func in ops:
                self.calls.append(MatmulCall(func, tuple(spec(a) for a in args),
                                             tuple((k, spec(v)) for k, v in kwargs.items())))
            return func(*args, **kwargs)

    with Recorder() as recorder:
        work()
    return recorder.calls


def matmul_flops(calls: list[MatmulCall]) -> float:
    """FLOPs of the calls (2 per multiply-accumulate), as torch's flop counter counts them."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    from torch.utils.flop_counter import FlopCounterMode

    run = replay_loop(calls, "cpu", 1)
    with FlopCounterMode(display=False) as counter:
        run()
    return float(counter.get_total_flops())


def replay_loop(calls: list[MatmulCall], device: torch.device | str, repeats: int) -> Callable[[], float]:
    """A loop running ``calls`` ``repeats`` times on fresh random tensors of their layouts (made once),
    returning its seconds."""
    # lazy: loads torch ~6 s (cold); not every user of this module needs it
    import torch

    generator = torch.Generator().manual_seed(0)

    def make(value: Any) -> Any:
        if not isinstance(value, TensorSpec):
            return value
        size = 1 + sum((n - 1) * s for n, s in zip(value.shape, value.stride, strict=True))
        storage = torch.randn(size, generator=generator).to(device=device, dtype=value.dtype)
        return torch.as_strided(storage, value.shape, value.stride)

    prepared = [(c.op, tuple(make(a) for a in c.args), {k: make(v) for k, v in c.kwargs}) for c in calls]

    def run() -> float:
        start = time.perf_counter()
        for _ in range(repeats):
            for op, args, kwargs in prepared:
                op(*args, **kwargs)
        sync(torch.device(device))
        return time.perf_counter() - start

    return run
