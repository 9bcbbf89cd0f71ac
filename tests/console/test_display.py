import pytest

from console.display import Units, fill_bar, limit_bar, sparkline
from titan_driver.units import LBF


def test_units_convert_both_ways():
    u = Units(imperial=True)
    assert u.force(88.964432) == pytest.approx(20.0, rel=1e-6)
    assert u.length(0.0254) == pytest.approx(1.0)
    assert u.moment(0.112984829) == pytest.approx(1.0, rel=1e-6)
    assert u.dof_to_si(2, 20.0) == pytest.approx(20.0 * LBF)
    assert Units().dof(4, 3.0) == 3.0


def test_limit_bar_places_marker_between_limits():
    assert limit_bar(0.0, -1.0, 1.0, 12) == "[─────●────]"
    assert limit_bar(-1.0, -1.0, 1.0, 12).index("●") == 1
    assert limit_bar(5.0, -1.0, 1.0, 12).index("●") == 10
    assert limit_bar(None, -1.0, 1.0, 12) == "[??????????]"


def test_fill_bar_against_threshold():
    assert fill_bar(5.0, 10.0, 10) == "█████·····"
    assert fill_bar(-10.0, 10.0, 10) == "██████████"
    assert fill_bar(20.0, 10.0, 10) == "█████████!"


def test_sparkline_scales_min_to_max():
    assert sparkline([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0], 8) == "▁▂▃▄▅▆▇█"
    assert sparkline([3.0, 3.0], 8) == "▁▁"
    assert len(sparkline(list(range(100)), 20)) == 20
