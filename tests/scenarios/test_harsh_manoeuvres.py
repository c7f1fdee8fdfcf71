"""The harsh manoeuvres: ISO 3888-2 obstacle avoidance at 12 m/s and a slalom at 14 m/s."""

from __future__ import annotations

import numpy as np
import pytest

from mcabench.registry import default_ids, scenario_generator
from mcabench.scenarios.iso3888_2 import (
    SECTION_LENGTHS,
    lane_centres,
    lane_widths,
    lc_trajectory,
)
from mcabench.scenarios.slalom import CONE_SPACING, N_CONES, slalom_path, slalom_trajectory

DT = 0.012


def test_iso3888_2_track_is_the_standards_table() -> None:
    # ISO 3888-2:2011 Table 1: 61 m in five sections; widths for a 1.68 m car.
    assert sum(SECTION_LENGTHS) == 61.0
    assert SECTION_LENGTHS == (12.0, 13.5, 11.0, 12.5, 12.0)
    w1, w3, w5 = lane_widths(1.68)
    assert (w1, w3, w5) == pytest.approx((2.098, 2.68, 3.0))  # 1.3 w + 0.25 = 2.434 < 3
    assert lane_widths(2.2)[2] == pytest.approx(3.11)  # a wide car: 1.3 w + 0.25
    # Lane 3's right cone line 1 m left of lane 1's left one; lane 5 shares lane 1's right.
    assert lane_centres(1.68) == pytest.approx((0.0, 1.049 + 1.0 + 1.34, -1.049 + 1.5))


def _clearance(traj, x0: float, x1: float, y_right: float, y_left: float) -> float:
    """Smallest distance of the body's corners inside [x0, x1] to the cone lines, m."""
    corners = traj.corners()  # (4, n, 2)
    cx, cy = corners[..., 0], corners[..., 1]
    inside = (cx >= x0) & (cx <= x1)
    return float(min(np.min(y_left - cy[inside]), np.min(cy[inside] - y_right)))


def test_iso3888_2_run_stays_inside_every_gate() -> None:
    traj = lc_trajectory()
    w = traj.params.width
    (w1, w3, w5), (c1, c3, c5) = lane_widths(w), lane_centres(w)
    ends = np.cumsum(SECTION_LENGTHS)
    gates = [
        (0.0, ends[0], c1 - w1 / 2, c1 + w1 / 2),
        (ends[1], ends[2], c3 - w3 / 2, c3 + w3 / 2),
        (ends[3], ends[4], c5 - w5 / 2, c5 + w5 / 2),
    ]
    for x0, x1, right, left in gates:
        assert _clearance(traj, x0, x1, right, left) > 0.0


@pytest.mark.parametrize(
    ("scenario_id", "f_peak", "omega_peak_deg_s"),
    [("iso3888-2-lc", (6.9, 7.0), 14.4), ("slalom", (7.17, 7.17), 8.8)],
)
def test_harsh_manoeuvres_peak_at_6_to_8_m_s2(
    scenario_id: str, f_peak: tuple[float, float], omega_peak_deg_s: float
) -> None:
    gen = scenario_generator(scenario_id)
    sc = gen.generate(seed=0, dt=DT)
    assert not gen.seeded
    # Golden peaks of the deterministic run, 0.5% tolerance; both within 6-8 m/s^2.
    assert sc.f_v.max() == pytest.approx(f_peak[0], rel=5e-3)
    assert -sc.f_v.min() == pytest.approx(f_peak[1], rel=5e-3)
    assert 6.0 <= sc.f_v.max() <= 8.0 and 6.0 <= -sc.f_v.min() <= 8.0
    assert np.rad2deg(np.abs(sc.omega_v).max()) == pytest.approx(omega_peak_deg_s, rel=5e-3)
    # Starts in straight running, ends settled.
    assert sc.f_v[0] == 0.0 and sc.omega_v[0] == 0.0
    assert abs(sc.f_v[-1]) < 0.05 and abs(sc.omega_v[-1]) < 2e-3
    again = gen.generate(seed=7, dt=DT)
    np.testing.assert_array_equal(again.f_v, sc.f_v)


def test_slalom_passes_each_cone_on_alternate_sides() -> None:
    x_cones = np.arange(N_CONES) * CONE_SPACING
    y = slalom_path(x_cones)
    np.testing.assert_allclose(y, 1.4 * (-1.0) ** np.arange(N_CONES), atol=1e-12)
    traj = slalom_trajectory()
    # The car's centre passes beside each cone (index of the sample nearest in x).
    for xc, side in zip(x_cones, (-1.0) ** np.arange(N_CONES), strict=True):
        k = int(np.argmin(np.abs(traj.x - xc)))
        assert side * traj.y[k] > 0.5


def test_harsh_manoeuvres_are_not_on_the_default_board() -> None:
    ids = default_ids("scenario")
    assert "iso3888-2-lc" not in ids and "slalom" not in ids
    assert "iso3888-1-dlc" in ids
