"""Hostile names and outputs, third pass (issue 21, items 5-9): derived file names that never collide,
a regression gate that cannot pass by comparing nothing, a method's bad estimates failing its own job,
a report that tells nothing it need not, and one-line messages that point the right way."""

from __future__ import annotations

import numpy as np
import pytest

from scrbench.errors import ScrbenchError
from scrbench.methods.base import Estimate, check_estimates

# -- item 7: a method's bad output is the method's failure ----------------------------------------------

IDS = ["q0", "q1"]


def _estimates(**change) -> list[Estimate]:
    out = [Estimate("q0", np.eye(4), inliers=10, seconds=0.01), Estimate("q1", None, inliers=0, seconds=0.02)]
    for field, value in change.items():
        setattr(out[0], field, value)
    return out


def test_sound_estimates_pass_the_check():
    given = _estimates()
    assert all(a is b for a, b in zip(check_estimates("m", given, IDS), given, strict=True))
    assert len(check_estimates("m", iter(_estimates(seconds=0, inliers=np.int64(3))), IDS)) == 2


@pytest.mark.parametrize("change, field", [
    ({"seconds": -1.0}, "seconds"), ({"seconds": float("nan")}, "seconds"), ({"seconds": float("inf")}, "seconds"),
    ({"seconds": "1"}, "seconds"), ({"inliers": -1}, "inliers"), ({"inliers": 2.5}, "inliers"),
    ({"cam_to_world": np.full((4, 4), np.nan)}, "cam_to_world"), ({"cam_to_world": np.eye(3)}, "cam_to_world"),
    ({"cam_to_world": 2 * np.eye(4)}, "cam_to_world"), ({"cam_to_world": np.diag([1.0, 1, -1, 1])}, "cam_to_world"),
    ({"cam_to_world": [["a"] * 4] * 4}, "cam_to_world"), ({"frame_id": "q9"}, "frame_id"),
    ({"frame_id": 0}, "frame_id"), ({"frame_id": "q1"}, "frame_id"),
])
def test_each_bad_field_is_one_line_naming_the_method_and_the_field(change, field):
    with pytest.raises(ScrbenchError) as info:
        check_estimates("my-plugin", _estimates(**change), IDS)
    message = str(info.value)
    assert message.startswith("method 'my-plugin': ") and field in message and "\n" not in message, message


def test_missing_reordered_and_foreign_estimates_are_refused():
    with pytest.raises(ScrbenchError, match=r"1 estimates for 2 queries \(no estimate for frame 'q1'\)"):
        check_estimates("m", _estimates()[:1], IDS)
    with pytest.raises(ScrbenchError, match="not in the order of the queries"):
        check_estimates("m", _estimates()[::-1], IDS)
    with pytest.raises(ScrbenchError, match="is a dict, not an Estimate"):
        check_estimates("m", [{"frame_id": "q0"}], IDS)
    with pytest.raises(ScrbenchError, match="localize returned NoneType"):
        check_estimates("m", None, IDS)
    with pytest.raises(ScrbenchError, match=r"^method 'm': 0 estimates for 1 queries"):
        check_estimates("m", [], ["q0"])
