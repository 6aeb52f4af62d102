"""Tolerances of the actual world (docs/DESIGN.md §3.2): the contact rules
over-approximate every admissible world, and the checker decides for all of them.

The contact rules are tested against brute force: a world is one friction
coefficient in [μ_min, μ_max] and one contact normal within ε_θ of nominal;
what the part does there under the plain damper rule (DESIGN §1) must be a
behaviour that both the planner's arcs (mechanics) and the checker's exact
arcs allow.
"""

from __future__ import annotations

import json
import math
from fractions import Fraction as Q
from pathlib import Path

import numpy as np
import pytest

from finemotion import taskmodel
from finemotion.core import certify as cert
from finemotion.core import mechanics as mech
from finemotion.core.synthesis import synthesize

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _world_behaviour(v: float, normal: float, mu: float, s: float) -> str:
    """What the part does pushing along direction ``v`` on a wall with inward normal ``normal``."""
    down = normal + math.pi
    alpha = mech.wrap(v - down)  # signed angle from −n
    if abs(alpha) > math.pi / 2:
        return "leave"
    speed = math.sin(abs(alpha)) - mu * math.cos(alpha)
    if speed <= s:
        return "stop" if speed <= 0 else "creep-" + ("forward" if alpha > 0 else "back")
    return "forward" if alpha > 0 else "back"


def _in(arc, d: float) -> bool:
    return arc[1] >= 0 and mech.angular_distance(arc[0], d) <= arc[1]


@pytest.mark.parametrize("seed", range(6))
def test_contact_arcs_contain_what_every_admissible_world_does(seed):
    rng = np.random.default_rng(seed)
    for _ in range(300):
        normal = rng.uniform(-math.pi, math.pi)
        lo = rng.uniform(0, 1.0)
        hi = lo * rng.uniform(1.0, 1.5)
        tilt = rng.uniform(0, 0.2)
        s = rng.choice([0.0, 0.05])
        stop, phi = mech.surface_angles(lo, hi, s, tilt)
        arcs = dict(zip(("stop", "forward", "back", "leave"), mech._edge_arcs(normal, stop, phi, tilt)))
        t = (math.cos(normal - math.pi / 2), math.sin(normal - math.pi / 2))
        q_t = (Q(t[0]), Q(t[1]))
        T = cert.tan_upper(Q(tilt))
        exact = dict(
            zip(
                ("stop", "forward", "back", "leave"),
                cert.surface_arcs(q_t, Q(lo), cert.stop_tangent(Q(hi), s), T),
            )
        )
        for _ in range(20):
            mu = rng.uniform(lo, hi)
            tau = rng.uniform(-tilt, tilt)
            v = rng.uniform(-math.pi, math.pi)
            did = _world_behaviour(v, normal + tau, mu, s)
            # The world's tangent is turned by tau too, so "forward" keeps its meaning.
            need = ["stop", did[len("creep-") :]] if did.startswith("creep-") else [did]
            vq = (Q(math.cos(v)), Q(math.sin(v)))
            for k in need:
                assert _in(arcs[k], v), (k, did, normal, lo, hi, tilt, s, mu, tau, v)
                assert cert.in_arc(cert.pang(vq), exact[k]), (k, did, normal, lo, hi, tilt, s, mu, tau, v)


def test_without_tolerances_the_contact_arcs_are_exactly_the_nominal_ones():
    for mu, s in ((0.25, 0.0), (0.25, 0.05), (0.0, 0.05)):
        stop, phi = mech.surface_angles(mu, mu, s)
        assert stop == mech.stop_angle(mu, s) and phi == min(stop, math.atan(mu))
        t, dn = (Q(1), Q(0)), (Q(0), Q(-1))
        m, top = Q(mu), cert.stop_tangent(Q(mu), s)
        assert cert.tilted_tangents(m, top, Q(0)) == (m, top)
        # The nominal wall's arcs, written out: stop, slide +t, slide −t, leave.
        assert cert.surface_arcs(t, m, top, Q(0)) == (
            cert.arc((Q(0) - top, Q(-1)), (top, Q(-1))),
            cert.arc((m, Q(-1)), t),
            cert.arc((Q(-1), Q(0)), (-m, Q(-1))),
            cert.arc(t, (Q(-1), Q(0))),
        )
        assert dn == cert.neg(cert.left(t))


def test_a_push_just_above_the_tangent_may_slide_when_the_normal_may_tilt():
    # Floor (n = +y), command 0.5° above the +x tangent: nominally it leaves.
    cone = (math.radians(0.5), 0.001)
    stop, phi = mech.surface_angles(0.25, 0.25, 0.05)
    assert not mech.edge_behaviour(cone, math.pi / 2, stop, phi).slide_forward
    stop, phi = mech.surface_angles(0.25, 0.25, 0.05, tilt=0.02)
    assert mech.edge_behaviour(cone, math.pi / 2, stop, phi, tilt=0.02).slide_forward


def _task(name: str, **tolerances):
    t = json.loads((EXAMPLES / f"{name}.json").read_text())
    if tolerances:
        t["tolerances"] = tolerances
    return taskmodel.parse_task_json(json.dumps(t))[1]


@pytest.fixture(scope="module")
def fig17_nominal(planned):
    r = planned("lmt-fig17-sensing")[2]
    assert r.certified
    return r.strategy


#: The tolerances the tolerant strategies are planned for.
TOLERANCES = {"geometry": 0.02, "orientation": 0.01, "frictionMin": 0.2, "frictionMax": 0.3}
_TOLERANT: dict = {}


def _tolerant(name: str):
    """``(task, SynthesisResult)``: the reference task with :data:`TOLERANCES`, planned once per module."""
    if name not in _TOLERANT:
        task = _task(name, **TOLERANCES)
        _TOLERANT[name] = (task, synthesize(task))
    return _TOLERANT[name]


def test_a_nominal_strategy_is_not_certified_for_a_placement_error_it_cannot_absorb(fig17_nominal):
    # δ as large as ε_c: observations may lie 2 ε_c away; the levels' regions were cut for ε_c.
    task = _task("lmt-fig17-sensing", geometry=0.6)
    c = cert.check(task, fig17_nominal)
    assert not c.certified
    assert c.tolerances is not None and c.tolerances.geometry == 0.6


def test_a_nominal_strategy_is_not_certified_when_the_friction_may_be_higher(fig17_nominal):
    # μ up to 3: every push within 71.6° of the normal may stick, also where the strategy slides.
    task = _task("lmt-fig17-sensing", frictionMax=3.0)
    c = cert.check(task, fig17_nominal)
    assert not c.certified
    assert [(f.min, f.max) for f in c.tolerances.friction] == [(0.25, 3.0)]


@pytest.mark.parametrize("name", ["lmt-fig10-biased-search", pytest.param("lmt-fig17-sensing", marks=pytest.mark.deep)])
def test_a_strategy_planned_within_tolerances_is_certified_for_them(name):
    task, r = _tolerant(name)
    assert r.certified, r.reason
    c = cert.check(task, r.strategy)
    assert c.certified
    assert c.tolerances.to_dict() == {
        "geometry": 0.02,
        "orientation": 0.01,
        "friction": [{"min": 0.2, "max": 0.3}],
    }
    # The strategy records the sensing bound it was planned for: ε_c + δ.
    assert r.strategy.assumptions.position_uncertainty == pytest.approx(task.eps_c + 0.02)


def test_in_sampled_worlds_the_tolerant_strategy_succeeds_and_the_worlds_can_break_one(fig17_nominal):
    from finemotion.core.closedloop import simulate_strategy
    from finemotion.executor import Executor

    task, tolerant = _tolerant("lmt-fig10-biased-search")  # planned for the test above (fig17 is its deep case)
    assert tolerant.certified
    robust = simulate_strategy(task, tolerant.strategy, Executor, 250, seed=3, sensing="at-bound")
    assert robust.worlds > 1
    assert robust.successes == robust.runs, robust.failures[:3]
    # Worlds far outside what the nominal strategy was planned for do break it.
    far = _task("lmt-fig17-sensing", geometry=1.0)
    broken = simulate_strategy(far, fig17_nominal, Executor, 200, seed=3, sensing="at-bound")
    assert broken.successes < broken.runs


@pytest.mark.parametrize("name", ["lmt-fig10-biased-search", "lmt-fig17-sensing"])
def test_the_robustness_radius_is_what_the_whole_check_confirms(planned, name):
    task = _task(name)
    r = planned(name)[2]
    assert r.certified
    radii = {x.level: x.radius for x in r.certificate.robustness}
    assert set(radii) == {lv.level for lv in r.strategy.levels}
    smallest = min(radii.values())
    assert all(0 <= v <= 1.001 * task.eps_c for v in radii.values())  # at most the halo's width
    if smallest > 0:
        # Every observation off by up to ε_c + 0.9 r is still handled: the whole
        # check passes with that much placement error.
        assert cert.check(_task(name, geometry=0.9 * smallest), r.strategy).certified
    # Far beyond the halo no region takes the observation.
    assert not cert.check(_task(name, geometry=2.5 * task.eps_c), r.strategy).certified


@pytest.mark.parametrize("value", [float("nan"), 0.5, 11.0, -1.0])
def test_a_strategy_with_a_bad_stop_margin_is_not_certified_naming_the_field(value, fig17_nominal):
    import dataclasses

    bad = dataclasses.replace(
        fig17_nominal, assumptions=dataclasses.replace(fig17_nominal.assumptions, stop_speed_margin=value)
    )
    c = cert.check(_task("lmt-fig17-sensing"), bad)
    assert not c.certified
    assert any("stopSpeedMargin" in o.detail for o in c.obligations)


def test_the_stop_margin_makes_slow_slides_possible_ends():
    # On a floor with μ = 0.25 a push 30° from the normal slides at
    # sin 30° − 0.25 cos 30° ≈ 0.28 of nominal: a possible end only when
    # k × s exceeds that.
    a1, _ = mech.surface_angles(0.25, 0.25, 0.1)
    a3, _ = mech.surface_angles(0.25, 0.25, 0.3)
    assert a1 < math.radians(30) < a3


def _vertex_world(t1, t2, lo):
    from finemotion.core.geometry import CSurface, FreeSpace
    from finemotion.core.simulate import DamperWorld

    a, b = (-3 * t1[0], -3 * t1[1]), (3 * t2[0], 3 * t2[1])
    surfaces = (CSurface(a, (0.0, 0.0), (-t1[1], t1[0]), lo), CSurface((0.0, 0.0), b, (-t2[1], t2[0]), lo))
    return DamperWorld(FreeSpace(None, (-10, -10, 10, 10), [], surfaces))


@pytest.mark.parametrize("seed", range(3))
def test_vertex_arcs_contain_what_the_simulator_does_in_every_admissible_world(seed):
    """Concave corners (wedges included: two stop cones spanning a half-turn
    stick every push into the walls) and convex vertices, under friction
    ranges and tilted normals, against the damper simulator's own rule."""
    from finemotion.core import simulate as sim

    rng = np.random.default_rng(seed)
    for _ in range(60):
        a_in = rng.uniform(-math.pi, math.pi)
        turn = rng.choice([1, -1]) * rng.uniform(0.05, math.pi - 0.05)
        q1 = (Q(round(math.cos(a_in) * 1e6), 10**6), Q(round(math.sin(a_in) * 1e6), 10**6))
        q2 = (Q(round(math.cos(a_in + turn) * 1e6), 10**6), Q(round(math.sin(a_in + turn) * 1e6), 10**6))
        t1, t2 = (float(q1[0]), float(q1[1])), (float(q2[0]), float(q2[1]))
        a_in, a_out = math.atan2(t1[1], t1[0]), math.atan2(t2[1], t2[0])
        turn = mech.wrap(a_out - a_in)
        lo = float(rng.choice([0.0, rng.uniform(0, 1.0)]))
        hi = lo * rng.uniform(1.0, 2.0) + float(rng.choice([0.0, rng.uniform(0, 0.5)]))
        tilt = float(rng.choice([0.0, rng.uniform(0, 0.2), 0.2]))
        s = float(rng.choice([0.0, 0.05, 0.3]))
        stop, phi = mech.surface_angles(lo, hi, s, tilt)
        p_stop, p_back, p_fwd, p_free = mech.vertex_arcs(
            a_in + math.pi / 2, a_out + math.pi / 2, stop, stop, turn, phi, phi, tilt
        )
        T = cert.tan_upper(Q(tilt))
        stops, back, fwd, free = cert.corner_arcs(q1, q2, Q(lo), cert.stop_tangent(Q(hi), s), T)
        base = _vertex_world(t1, t2, lo)
        for _ in range(6):
            mus = [float(rng.choice([lo, hi, rng.uniform(lo, hi)])) for _ in range(2)]
            taus = [float(rng.choice([-tilt, tilt, rng.uniform(-tilt, tilt)])) for _ in range(2)]
            world = base.with_contact(mus, taus)
            vtx = next(v for v in world.vertices if math.hypot(*v.point) < 1e-9)
            for v in rng.uniform(-math.pi, math.pi, 40):
                v0 = np.array([math.cos(v), math.sin(v)])
                sec = world._pick_sector(vtx, v0)
                mode, speed, _ = world._sector_modes(sec, v0[None, :], 1.0)
                mode, speed = int(mode[0]), float(speed[0])
                if mode in (sim._M_SLIDE_A, sim._M_SLIDE_B):
                    r = sec.r_cw if mode == sim._M_SLIDE_A else sec.r_ccw
                    kind = "fwd" if abs(r[0] - t2[0]) + abs(r[1] - t2[1]) < 1e-4 else "back"
                    need = [kind] + (["stop"] if speed <= s else [])
                else:
                    need = ["stop"] if mode == sim._M_STICK else ["free"]
                pv = cert.pang((Q(v0[0]), Q(v0[1])))
                for k in need:
                    planner = {
                        "stop": _in(p_stop, v),
                        "back": _in(p_back, v),
                        "fwd": _in(p_fwd, v),
                        "free": any(_in(f, v) for f in p_free),
                    }[k]
                    exact = {
                        "stop": any(cert.in_arc(pv, a) for a in stops),
                        "back": cert.in_arc(pv, back),
                        "fwd": cert.in_arc(pv, fwd),
                        "free": any(cert.in_arc(pv, f) for f in free),
                    }[k]
                    assert planner and exact, (k, planner, exact, turn, lo, hi, tilt, s, mus, taus, v)
