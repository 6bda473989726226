"""The performance targets: which figure, compared how, to what, and what it measures.

``targets(figures)`` checks them against the figures of one bench run (stored runs included): a
target whose figure is absent (its step not run, or a smaller size) is "not measured", not missed.
The pose targets read the in-run estimates of ACE's C++ RANSAC time (see ``steps.pose``).

Who checks them: ``scrbench bench`` (it prints each as met or MISSED) and the on-demand benchmark
envs (``tox -e bench-targets``, ``tox -e bench-full``: pytest's ``--bench-targets``). The default
``tox`` runs the same benchmarks and only records these figures: a speed measured beside other
processes is not a test result (docs/performance.md, "Targets").
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from scrbench.benchmark.perf.steps.pose import ACE_CPP_MEDIAN_CM, DSAC_BACKEND, INLIER_FRACTIONS
from scrbench.benchmark.perf.steps.store import COMMANDS as STORE_COMMANDS

#: The default pose backend's time as a fraction of ACE's C++ RANSAC time, at most.
POSE_TARGET_FRACTION = 0.7
#: DSAC*'s RANSAC (the ``dsac`` backend) as a fraction of ACE's C++ RANSAC time, at most.
DSAC_TARGET_FRACTION = 1.0

OPS: dict[str, Callable[[float, float], bool]] = {">=": operator.ge, "<=": operator.le, "<": operator.lt}
#: Largest accepted growth exponent of a store command's CPU seconds in the number of runs: linear (1),
#: with room for noise (docs/performance.md).
MAX_STORE_EXPONENT = 1.3


@dataclass(frozen=True)
class Target:
    figure: str
    op: str           # one of OPS
    value: float
    measures: str     # what the figure measures, for people reading the output

    def met(self, figures: dict[str, float]) -> bool | None:
        """Whether the figure meets the target; None when it was not measured."""
        value = figures.get(self.figure)
        return None if value is None else bool(OPS[self.op](value, self.value))


def _pose_targets(label: str, fraction: float, who: str) -> tuple[Target, ...]:
    return tuple(Target(f"pose_{label}_vs_ace_cpp_{int(100 * f)}pct_ratio", ">=", 1 / fraction,
                        f"{who} at <= {fraction:g}x ACE's C++ RANSAC time, {int(100 * f)} % inliers")
                 for f in INLIER_FRACTIONS)


TARGETS: tuple[Target, ...] = (
    # issue 36: the trainer at >= 0.95x the bare loop and >= 70 % of the measured matmul peak of its precision
    Target("trainer_vs_bare_ratio", ">=", 0.95, "head trainer speed against a bare PyTorch loop of the same steps"),
    Target("trainer_peak_fraction", ">=", 0.7, "head trainer FLOP/s against the square matmul of its precision"),
    # issue 36: the fill at >= 0.9x the bare backbone forward over the same images
    Target("fill_vs_backbone_ratio", ">=", 0.9, "buffer fill speed against the bare backbone, one image at a time"),
    # measured 0.81 to 0.92 on 2 idle cores, 0.58 in a CI run beside a two-worker suite run (load 5-6): a
    # guard against the augmentation or the copies growing by half or more
    Target("fill_vs_batched_backbone_ratio", ">=", 0.4, "buffer fill speed against its own batched forward passes"),
    *_pose_targets("default", POSE_TARGET_FRACTION, "default pose backend"),
    Target("score_1m_s", "<", 0.5, "seconds to score a million estimates"),
    # speed floors against the calibration matmul (reference CPU seconds / the step's CPU seconds,
    # interleaved), the seconds targets' stand-ins on a shared machine: each about half the lowest ratio
    # measured at load 16 and at load 30 (0.18-0.21, 0.021-0.022, 0.031-0.036; docs/performance.md)
    Target("score_vs_reference_ratio", ">=", 0.09, "scoring speed against the calibration matmul"),
    Target("tables_vs_reference_ratio", ">=", 0.01, "table export speed against the calibration matmul"),
    Target("mask_vs_reference_ratio", ">=", 0.015, "EGFS mask step speed against the calibration matmul"),
    # issue 24's figures on a store of 1,000 runs x 2,000 queries (the full size's store step)
    Target("store_runs_1000_s", "<", 0.5, "seconds of `scrbench runs --store F` on a 1,000-run store"),
    *(Target(f"store_{command}_1000_s", "<", 2.0, f"seconds of `scrbench {command}` on a 1,000-run store")
      for command in ("tables", "history", "compare")),
    *(Target(f"store_{command}_again_1000_s", "<", 2.0,
             f"seconds of a second `scrbench {command}` on the unchanged 1,000-run store")
      for command in ("tables", "compare")),
    Target("store_report_1000_s", "<", 60.0, "seconds of `scrbench report --html` on a 1,000-run store, new folder"),
    Target("store_report_again_1000_s", "<", 5.0, "seconds of `scrbench report --html` again, unchanged store"),
    Target("store_report_1000_site_mib", "<", 50.0, "MiB of the report site of a 1,000-run store"),
    *(Target(f"store_{command}_growth_exponent", "<=", MAX_STORE_EXPONENT,
             f"growth exponent in the store's runs of the CPU seconds of `scrbench {command.removesuffix('_again')}`"
             + (" again" if command.endswith("_again") else "") + " (1: linear)")
      for command in STORE_COMMANDS),
)

#: Where the pose solver has DSAC*'s RANSAC: as fast as ACE's C++ RANSAC at an equal or better median error.
DSAC_TARGETS: tuple[Target, ...] = (
    *_pose_targets(DSAC_BACKEND, DSAC_TARGET_FRACTION, "DSAC*'s RANSAC"),
    *(Target(f"pose_{DSAC_BACKEND}_{int(100 * f)}pct_median_cm", "<=", ACE_CPP_MEDIAN_CM,
             f"DSAC*'s RANSAC median camera-centre error (cm) at most ACE's C++ RANSAC's, {int(100 * f)} % inliers")
      for f in INLIER_FRACTIONS),
)


def active_targets() -> tuple[Target, ...]:
    """The targets that apply to this installation: the DSAC* ones only where the pose solver has it."""
    # lazy: loads cv2 ~0.4 s (cold); not every user of this module needs it
    from scrbench.methods.common.pose_solver import BACKENDS

    return TARGETS + (DSAC_TARGETS if DSAC_BACKEND in BACKENDS else ())


def targets(figures: dict[str, float], chosen: Sequence[Target] | None = None,
            ) -> list[tuple[str, str, float, float | None, bool | None]]:
    """(figure, op, target, value, met) per target of ``chosen`` (None: ``active_targets()``); value and
    met None where the figure was not measured."""
    return [(t.figure, t.op, t.value, figures.get(t.figure), t.met(figures))
            for t in (active_targets() if chosen is None else chosen)]
