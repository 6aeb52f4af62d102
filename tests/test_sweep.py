"""Single-motion direction sweep (finemotion.core.sweep) on LMT Fig. 10 and synthetic inputs."""

import doctest
import math
import threading
from pathlib import Path

import pytest
from shapely.geometry import Polygon

import finemotion.core.sweep as sweep_mod
from finemotion.taskio import load_task
from finemotion.core.geometry import build_free_space
from finemotion.core.projection import preimage
from finemotion.core.sweep import (
    SweepCancelled,
    SweepPoint,
    certifying_intervals,
    contains_direction,
    direction_sweep,
    interval_middle,
    interval_width,
    sweep_directions,
    widest_interval,
)

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
FIG10 = EXAMPLES / "lmt-fig10-biased-search.json"


@pytest.fixture(scope="module")
def fig10():
    _, task = load_task(FIG10)
    space = build_free_space(task)
    start = Polygon(task.start).intersection(space.region)
    goal = Polygon(task.goal)
    return task, space, start, goal


@pytest.fixture(scope="module")
def fig10_sweep(fig10):
    task, space, start, goal = fig10
    return direction_sweep(space, goal, start, task.eps_v, 72, stop_speed_fraction=task.options.stop_speed_fraction)


def pts(flags, offset=-math.pi):
    n = len(flags)
    return [SweepPoint(offset + 2 * math.pi * k / n, f, float(k)) for k, f in enumerate(flags)]


def deg(intervals):
    return [(round(math.degrees(a), 6), round(math.degrees(b), 6)) for a, b in intervals]


def test_doctests():
    result = doctest.testmod(sweep_mod)
    assert result.attempted > 0 and result.failed == 0


# --- LMT Fig. 10: the biased search --------------------------------------------------


def test_fig10_sweep_shape(fig10_sweep):
    assert len(fig10_sweep) == 72
    thetas = [p.theta for p in fig10_sweep]
    assert thetas == sorted(thetas)
    assert thetas[0] == -math.pi and thetas[-1] < math.pi
    assert all(p.strong_area >= 0 for p in fig10_sweep)


def test_fig10_has_a_certifying_interval(fig10_sweep):
    assert certifying_intervals(fig10_sweep)


def test_fig10_certifying_directions_lie_down_right_outside_the_friction_cone(fig10, fig10_sweep):
    task, space, _, _ = fig10
    phi = math.atan(task.friction)
    lo, hi = -math.pi / 2 + phi + task.eps_v, -phi - task.eps_v
    certifying = [p.theta for p in fig10_sweep if p.covers_start]
    assert certifying
    for theta in certifying:
        assert lo < theta < hi, math.degrees(theta)
    for a, b in certifying_intervals(fig10_sweep):
        assert lo < a <= b < hi


def test_fig10_straight_down_does_not_certify(fig10_sweep):
    down = [p for p in fig10_sweep if abs(p.theta + math.pi / 2) < 1e-12]
    assert len(down) == 1 and not down[0].covers_start


def test_fig10_sweep_agrees_with_preimage(fig10, fig10_sweep):
    task, space, start, goal = fig10
    for p in fig10_sweep[::9] + [q for q in fig10_sweep if q.covers_start][:2]:
        pre = preimage(space, goal, p.theta, task.eps_v)
        assert pre.strong_contains(start) == p.covers_start
        assert pre.strong_region.area == pytest.approx(p.strong_area)


def test_fig10_covering_area_contains_the_start(fig10, fig10_sweep):
    _, _, start, _ = fig10
    for p in fig10_sweep:
        if p.covers_start:
            assert p.strong_area >= start.area


# --- callbacks and arguments -----------------------------------------------------------


def test_progress_is_reported_for_every_direction(fig10):
    task, space, start, goal = fig10
    calls = []
    direction_sweep(space, goal, start, task.eps_v, 6, progress=lambda done, total: calls.append((done, total)))
    assert calls == [(k, 6) for k in range(1, 7)]


def test_cancel_stops_with_partial_results(fig10):
    task, space, start, goal = fig10
    seen = []

    def cancel():
        return len(seen) >= 3

    with pytest.raises(SweepCancelled) as info:
        direction_sweep(space, goal, start, task.eps_v, 12, progress=lambda d, t: seen.append(d), cancel=cancel)
    assert len(info.value.points) == 3 and info.value.total == 12


def test_cancel_accepts_an_event(fig10):
    task, space, start, goal = fig10
    event = threading.Event()
    event.set()
    with pytest.raises(SweepCancelled) as info:
        direction_sweep(space, goal, start, task.eps_v, 4, cancel=event.is_set)
    assert info.value.points == []


def test_empty_start_region_is_covered_by_nothing(fig10):
    task, space, _, goal = fig10
    result = direction_sweep(space, goal, Polygon(), task.eps_v, 8)
    assert not any(p.covers_start for p in result)


@pytest.mark.parametrize("n", [0, -3, 2.5, True])
def test_bad_number_of_directions(n):
    with pytest.raises(ValueError):
        sweep_directions(n)


def test_sweep_directions_are_uniform():
    thetas = sweep_directions(72)
    assert len(thetas) == 72
    steps = [b - a for a, b in zip(thetas, thetas[1:])]
    assert all(s == pytest.approx(2 * math.pi / 72) for s in steps)


# --- certifying_intervals on synthetic inputs ------------------------------------------


def test_intervals_none_and_empty():
    assert certifying_intervals([]) == []
    assert certifying_intervals(pts([False] * 8)) == []


def test_intervals_simple_runs():
    flags = [False, True, True, False, True, False, False, False]
    assert deg(certifying_intervals(pts(flags))) == [(-135, -90), (0, 0)]


def test_intervals_wrap_around():
    flags = [True, True, False, False, False, False, False, True]
    ((lo, hi),) = certifying_intervals(pts(flags))
    assert math.degrees(lo) == pytest.approx(135)
    assert math.degrees(hi) == pytest.approx(225)
    assert math.degrees(interval_width((lo, hi))) == pytest.approx(90)
    assert math.degrees(interval_middle((lo, hi))) == pytest.approx(180)
    assert contains_direction((lo, hi), math.radians(-150))
    assert contains_direction((lo, hi), math.radians(150))
    assert not contains_direction((lo, hi), 0.0)


def test_intervals_wrap_around_with_other_runs():
    flags = [True, False, True, False, False, True, True]
    out = certifying_intervals(pts(flags))
    assert len(out) == 2
    step = 360 / 7
    assert deg(out)[0] == (round(-180 + 2 * step, 6), round(-180 + 2 * step, 6))
    lo, hi = out[1]
    assert math.degrees(lo) == pytest.approx(-180 + 5 * step)
    assert math.degrees(hi) == pytest.approx(180)


def test_intervals_all_directions():
    out = certifying_intervals(pts([True] * 6))
    assert len(out) == 1
    lo, hi = out[0]
    assert lo == -math.pi and hi == pytest.approx(math.pi - 2 * math.pi / 6)


def test_intervals_single_point():
    assert certifying_intervals([SweepPoint(0.3, True, 1.0)]) == [(0.3, 0.3)]
    assert certifying_intervals([SweepPoint(0.3, False, 1.0)]) == []


def test_intervals_ignore_input_order():
    p = pts([True, False, True, True, False, False])
    assert certifying_intervals(list(reversed(p))) == certifying_intervals(p)


def test_partial_sweep_does_not_wrap():
    # Only half the circle was sampled (e.g. a cancelled sweep): the first and
    # last samples are not neighbours, so their runs stay separate.
    half = [
        SweepPoint(-math.pi + k * math.pi / 8, f, 0.0)
        for k, f in enumerate([True, False, False, False, False, False, False, True])
    ]
    out = certifying_intervals(half)
    assert len(out) == 2 and all(a == b for a, b in out)


def test_intervals_contain_only_certifying_samples():
    flags = [False, True, True, True, False, True, False, True, True, False]
    p = pts(flags)
    for iv in certifying_intervals(p):
        inside = [q for q in p if contains_direction(iv, q.theta)]
        assert inside and all(q.covers_start for q in inside)
    assert sum(1 for q in p if any(contains_direction(iv, q.theta) for iv in certifying_intervals(p))) == sum(flags)


def test_widest_interval():
    ivs = certifying_intervals(pts([True, False, True, True, True, True, False, True]))
    assert len(ivs) == 2
    assert widest_interval(ivs) == ivs[0]
    assert math.degrees(interval_width(ivs[1])) == pytest.approx(45)
    assert widest_interval([]) is None
