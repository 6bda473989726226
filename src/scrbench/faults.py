"""Fault-injection points: where the reliability tests kill the runner for real (SIGKILL, no cleanup,
no ``finally``), at a precise place instead of after a guessed delay.

A fault point is a named place in the code (``fault_point("store:record")``). It does nothing unless
the environment variable ``SCRBENCH_FAULT`` names it:

``SCRBENCH_FAULT=NAME``
    the process kills itself the first time it reaches ``NAME``;
``SCRBENCH_FAULT=NAME@K``
    ... the K-th time (counted per process), e.g. ``runner:localize@2`` dies while localizing the
    second job of an in-process suite, after the first job was recorded;
``SCRBENCH_FAULT_ONCE=FILE`` (optional, with the above)
    the fault fires only in the one process that manages to create ``FILE`` (exclusive create), so a
    pool or array of workers loses exactly one of them, and a rerun with the same environment does
    not die again.

Points in the harness: ``runner:localize`` (a job's model is trained, its queries not yet
localized), ``store:record`` (inside the store's write transaction, after the run, query and summary
rows are inserted and before the commit). Test plugins may call ``fault_point`` with their own names
(e.g. half-way through training).

The check is one dictionary look-up, so the points cost nothing in normal runs.

Deliberate degradations (the regression gate's own test, docs/compare.md) use the same variable:

``SCRBENCH_FAULT=degrade:iterations=F``
    every job trains for ``F`` times its profile's epochs (ACE's ``epochs`` and EGFS's ``egfs_epochs``,
    at least one): the methods run their own code on a shorter schedule, as a bug that cut the
    schedule would make them;
``SCRBENCH_FAULT=degrade:error=F``
    every estimated pose is moved so that its translation and rotation errors are ``F`` times what the
    method produced (the camera centre along its error, the rotation along its error's axis): an exact
    ``F``-fold degradation, the size a gate is designed to catch (exact for rotations while ``F`` times
    the error stays below 180 degrees; beyond, the rotation wraps around);
``degrade:iterations=0.5,error=1.5``
    both.

The runner reads it once per job (``degradation()``), applies it around the method (profile before
``map``, estimates after ``localize``; the methods never see it) and records the spec in the run's
``extra["fault"]``, so a degraded run is never mistaken for a real one.
"""

from __future__ import annotations

import dataclasses
import math
import os
import signal
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, TypeVar

from scrbench.defaults import FAULT_ENV, FAULT_ONCE_ENV
from scrbench.errors import ScrbenchError

if TYPE_CHECKING:  # the store imports this module; NumPy is loaded where a degradation needs it
    import numpy as np

DEGRADE = "degrade:"

_hits: dict[str, int] = {}


def _claim_once(path: str) -> bool:
    """True in the first process to get here (the file did not exist and this process made it)."""
    try:
        fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return False
    os.write(fd, f"{os.getpid()}\n".encode())
    os.close(fd)
    return True


def fault_point(name: str) -> None:
    """Kill this process with SIGKILL here if ``SCRBENCH_FAULT`` names this point (see the module doc)."""
    spec = os.environ.get(FAULT_ENV)
    if not spec:
        return
    target, _, nth = spec.partition("@")
    if target != name:
        return
    _hits[name] = _hits.get(name, 0) + 1
    if nth and _hits[name] != int(nth):
        return
    once = os.environ.get(FAULT_ONCE_ENV)
    if once and not _claim_once(once):
        return
    os.kill(os.getpid(), signal.SIGKILL)


# -- deliberate degradations ------------------------------------------------------------------------------


class _Profile(Protocol):
    """What a degradation needs of a profile (``scrbench.methods.profiles.Profile``, which this
    foundation module does not import): its name and ``replace``."""

    @property
    def name(self) -> str: ...

    def replace(self: ProfileT, **changes: Any) -> ProfileT: ...


class _Estimate(Protocol):
    """What a degradation needs of an estimate (``scrbench.methods.base.Estimate``, a dataclass)."""

    __dataclass_fields__: ClassVar[dict[str, Any]]

    @property
    def cam_to_world(self) -> Any: ...


ProfileT = TypeVar("ProfileT", bound=_Profile)
EstimateT = TypeVar("EstimateT", bound=_Estimate)


@dataclass(frozen=True)
class Degradation:
    """A deliberate degradation (see the module doc): factors on the training schedule and on the
    estimates' errors; ``spec`` is the variable's text, recorded with every degraded run."""

    spec: str
    iterations: float = 1.0
    error: float = 1.0

    def profile(self, profile: ProfileT) -> ProfileT:
        """``profile`` with its epochs scaled (the profile unchanged for a factor of 1)."""
        if self.iterations == 1.0:
            return profile
        scaled = {name: max(1, round(getattr(profile, name) * self.iterations)) for name in ("epochs", "egfs_epochs")}
        return profile.replace(name=f"{profile.name}+degraded", **scaled)

    def estimates(self, estimates: Iterable[EstimateT], gt_c2w: np.ndarray) -> list[EstimateT]:
        """``estimates`` with each pose's error scaled by ``error`` about the ground truth ``gt_c2w``."""
        if self.error == 1.0:
            return list(estimates)

        import numpy as np

        # lazy: loads scipy ~1.4 s (cold); not every user of this module needs it
        from scipy.spatial.transform import Rotation

        out: list[EstimateT] = []
        for est, gt in zip(estimates, gt_c2w, strict=True):
            if est.cam_to_world is None:
                out.append(est)
                continue
            T = np.array(est.cam_to_world, dtype=np.float64)
            delta = Rotation.from_matrix(T[:3, :3] @ gt[:3, :3].T).as_rotvec()
            T[:3, :3] = Rotation.from_rotvec(self.error * delta).as_matrix() @ gt[:3, :3]
            T[:3, 3] = gt[:3, 3] + self.error * (T[:3, 3] - gt[:3, 3])
            out.append(dataclasses.replace(est, cam_to_world=T))
        return out


def parse_degradation(spec: str) -> Degradation:
    """``degrade:iterations=F,error=F`` as a ``Degradation`` (one line naming the problem otherwise)."""
    body = spec[len(DEGRADE):] if spec.startswith(DEGRADE) else spec
    factors: dict[str, float] = {}
    for item in filter(None, (p.strip() for p in body.split(","))):
        name, sep, text = item.partition("=")
        if not sep or name not in ("iterations", "error"):
            raise ScrbenchError(f"{FAULT_ENV}={spec!r}: use degrade:iterations=F and/or error=F, got {item!r}")
        try:
            value = float(text)
        except ValueError:
            raise ScrbenchError(f"{FAULT_ENV}={spec!r}: {name} must be a number, got {text!r}") from None
        if not (value > 0 and math.isfinite(value)):
            raise ScrbenchError(f"{FAULT_ENV}={spec!r}: {name} must be a positive factor, got {text!r}")
        factors[name] = value
    if not factors:
        raise ScrbenchError(f"{FAULT_ENV}={spec!r}: name a factor, e.g. degrade:iterations=0.5")
    return Degradation(spec, **factors)


def degradation() -> Degradation | None:
    """The degradation ``SCRBENCH_FAULT`` asks for, or None (the normal case: one look-up)."""
    spec = os.environ.get(FAULT_ENV)
    if not spec or not spec.startswith(DEGRADE):
        return None
    return parse_degradation(spec)
