"""Actuator profiles and the APT unit scaling."""

from __future__ import annotations

import math

import pytest

from stage.errors import StageError
from stage.units import (
    ACTUATORS,
    acceleration_from_apt,
    acceleration_to_apt,
    counts_to_mm,
    get_actuator,
    mm_to_counts,
    move_duration_s,
    velocity_from_apt,
    velocity_to_apt,
)


def test_z9_scale_from_the_notes():
    z = get_actuator("z925")
    assert z.counts_per_mm == 34554.96
    assert z.nm_per_count == pytest.approx(28.94, abs=0.005)
    assert velocity_to_apt(1.0, z) == 772981
    assert acceleration_to_apt(1.0, z) == 264
    assert acceleration_to_apt(10.0, z) == 2638
    assert velocity_from_apt(velocity_to_apt(2.3, z), z) == pytest.approx(2.3, abs=2e-6)
    assert acceleration_from_apt(acceleration_to_apt(1.5, z), z) == pytest.approx(1.5, abs=3e-3)


def test_counts_roundtrip_and_travel():
    z = ACTUATORS["Z925"]
    assert mm_to_counts(1.0, z) == 34555
    assert counts_to_mm(mm_to_counts(12.345678, z), z) == pytest.approx(12.345678, abs=15e-6)
    assert [ACTUATORS[n].travel_mm for n in ("Z906", "Z912", "Z925", "Z825")] == [6, 12, 25, 25]


def test_unknown_actuator():
    with pytest.raises(StageError, match="unknown actuator 'Z999'"):
        get_actuator("Z999")


def test_move_duration_triangle_and_trapezoid():
    # 30 µm at 1.5 mm/s²: never reaches 2.3 mm/s, lasts 2·sqrt(d/a)
    assert move_duration_s(0.03, 2.3, 1.5) == pytest.approx(2 * math.sqrt(0.02))
    # 10 mm: d/v + v/a
    assert move_duration_s(-10.0, 2.0, 1.0) == pytest.approx(5.0 + 2.0)
    assert move_duration_s(0.0, 2.0, 1.0) == 0.0
    with pytest.raises(StageError, match="must be > 0"):
        move_duration_s(1.0, 0.0, 1.0)
