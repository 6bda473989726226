"""p-values of interval decisions and the family-wise procedures (``benchmark/scoring/multiplicity.py``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import false_discovery_control

from scrbench.benchmark.scoring.multiplicity import adjust, holm_floor_ok, p_beyond, p_within, tail_p


def test_holm_by_hand_and_bh_as_scipy_computes_it():
    p = [0.01, 0.04, 0.03, 0.005]
    # Holm: sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1, kept non-decreasing
    assert adjust(p, "holm") == pytest.approx([0.03, 0.06, 0.06, 0.02])
    rng = np.random.default_rng(3)
    many = rng.uniform(0, 0.2, 40)
    assert adjust(many, "bh") == pytest.approx(false_discovery_control(many, method="bh"))
    assert adjust(p, "none") == p


def test_nan_is_outside_the_family_and_unknown_procedures_are_refused():
    out = adjust([0.01, math.nan, 0.02], "holm")
    assert out[0] == pytest.approx(0.02) and math.isnan(out[1]) and out[2] == pytest.approx(0.02)
    with pytest.raises(ValueError, match="unknown procedure 'sidak'"):
        adjust([0.1], "sidak")


def test_p_values_read_the_samples_against_the_line():
    n = 999
    clear = np.linspace(1, 2, n)  # every sample on the claim's side
    assert p_beyond(clear) == tail_p(0, n) == pytest.approx(2 / 1000)
    assert p_beyond(-clear) == pytest.approx(2 / 1000)  # decisive the other way
    assert p_beyond(np.zeros(n)) == 1.0  # a tie: samples on the line count against both sides
    half = np.r_[np.full(25, -1.0), np.ones(n - 25)]  # 2.5 % below the line: the 95 % interval's edge
    assert p_beyond(half) == pytest.approx(2 * 26 / 1000)
    inside = np.linspace(-0.5, 0.5, n)
    assert p_within(inside, 1.0) == pytest.approx(2 / 1000)  # within the band
    assert p_within(inside + 3, 1.0) == pytest.approx(2 / 1000)  # beyond it
    assert p_within(np.linspace(0, 2, n), 1.0) > 0.5  # straddling its edge


def test_holm_floor_says_when_resamples_are_too_few_for_the_family():
    assert holm_floor_ok(48, 2000, 0.05) and not holm_floor_ok(48, 1000, 0.05) and holm_floor_ok(0, 1000, 0.05)
