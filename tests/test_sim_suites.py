"""Route suites and road pieces: seeded, LangAuto-like lengths, continuous routes with RoadOption labels."""

from __future__ import annotations

import numpy as np
import pytest

from lad_drive.errors import ConfigError
from lad_drive.sim import ModuleSpec, RouteSpec, load_sim_config, load_suite
from lad_drive.sim.navigation import plan_instructions
from lad_drive.sim.pieces import CHANGELANELEFT, LANEFOLLOW, LEFT, RIGHT, STRAIGHT
from lad_drive.sim.scene import build_scene


@pytest.fixture(scope="module")
def cfg():
    return load_sim_config()


def test_suites_are_deterministic_and_seed_dependent(cfg):
    a = load_suite("tiny", seed=1, cfg=cfg)
    assert [r.to_dict() for r in a] == [r.to_dict() for r in load_suite("tiny", seed=1, cfg=cfg)]
    assert [r.to_dict() for r in a] != [r.to_dict() for r in load_suite("tiny", seed=2, cfg=cfg)]
    assert len(a) == cfg.suites.tiny.num_routes
    assert RouteSpec.from_dict(a[0].to_dict()) == a[0]


@pytest.mark.parametrize("suite", ["tiny", "short"])
def test_route_lengths_follow_the_langauto_tracks(cfg, suite):
    lo, hi = cfg.suites[suite].length_m
    for spec in load_suite(suite, seed=0, cfg=cfg, num_routes=4):
        length = build_scene(spec, cfg.world.road).route.length
        assert lo <= length <= hi, (spec.route_id, length)


def test_crossroads_triplets_share_the_scene_and_differ_by_the_turn(cfg):
    routes = load_suite("crossroads", seed=0, cfg=cfg, num_routes=6)
    for triplet in (routes[0:3], routes[3:6]):
        assert len({r.scene_seed for r in triplet}) == 1 and len({r.weather_id for r in triplet}) == 1
        assert all(r.modules[0] == triplet[0].modules[0] for r in triplet), "identical approach"
        assert [r.modules[1].params["turn"] for r in triplet] == ["L", "S", "R"]
        scenes = [build_scene(r, cfg.world.road) for r in triplet]
        # Same road network (all arms exist in every variant), only the route differs.
        assert len({len(s.lanes) for s in scenes}) == 1
        options = [set(s.route.options[s.route.junction]) for s in scenes]
        assert options == [{LEFT}, {STRAIGHT}, {RIGHT}]
        ends = [s.route.points[-1] for s in scenes]
        approach = scenes[0].route.points[0]
        # Heading along +x: left exit ends at smaller y (y points right), right exit at larger y.
        assert ends[0][1] < approach[1] - 20 and ends[2][1] > approach[1] + 20 and abs(ends[1][1] - approach[1]) < 1


def test_unknown_suite_is_a_config_error(cfg):
    with pytest.raises(ConfigError, match="unknown suite"):
        load_suite("medium", cfg=cfg)


@pytest.mark.parametrize("module", [
    ModuleSpec("straight", {"length": 70.0, "lanes": 3, "lane_in": 2, "lane_out": 1, "change_at": 20.0}),
    ModuleSpec("intersection", {"turn": "L"}),
    ModuleSpec("tjunction", {"turn": "R"}),
    ModuleSpec("roundabout", {"exit": 3}),
])
def test_every_piece_gives_a_continuous_labelled_route(cfg, module):
    spec = RouteSpec("piece", "tiny", (module, ModuleSpec("intersection", {"turn": "S"})), 1, 1, 0, 0.0)
    scene = build_scene(spec, cfg.world.road)
    r = scene.route
    steps = np.linalg.norm(np.diff(r.points, axis=0), axis=1)
    assert steps.max() < 1.6 * cfg.world.road.sample_spacing_m, "no gaps where pieces join"
    dh = np.abs((np.diff(r.heading) + np.pi) % (2 * np.pi) - np.pi)
    assert dh.max() < 0.2, "no kinks"
    assert set(np.unique(r.options)) <= {1, 2, 3, 4, 5, 6} and r.options[0] == LANEFOLLOW
    if module.kind == "straight":
        assert CHANGELANELEFT in r.options, "lane 2 -> 1 is a change to the left (indices grow to the right)"
    else:
        assert r.junction.any() and r.options[r.junction][0] in (LEFT, RIGHT, STRAIGHT)
    # The manoeuvres are in route order and turn into LMDrive instruction ids along the route.
    stretches = plan_instructions(scene.manoeuvres, r.length, np.random.default_rng(0), distance_prob=0.0)
    assert stretches[0].start_s == 0.0 and stretches[-1].end_s == pytest.approx(r.length)
    assert all(a.end_s <= b.start_s + 1e-9 for a, b in zip(stretches, stretches[1:]))
    expected = {"straight": 34, "intersection": 4, "tjunction": 17, "roundabout": 24}[module.kind]
    assert expected in [st.instruction_id for st in stretches]


def test_training_routes_are_never_evaluation_routes():
    """`lad-data synth` collects the `train` suite: its routes come from their own seed stream, so no seed makes a
    training route equal to a route of an evaluation suite (the suite name is part of each route's seed)."""
    from lad_drive.sim.suites import load_suite

    for seed in (0, 42):
        train, tiny = load_suite("train", seed, num_routes=12), load_suite("tiny", seed)
        assert not {r.route_id for r in train} & {r.route_id for r in tiny}
        assert not {r.scene_seed for r in train} & {r.scene_seed for r in tiny}  # traffic and sensor noise differ
        # ... and so do the road pieces: the first routes of the two suites are not the same drive.
        assert [r.modules for r in train[:8]] != [r.modules for r in tiny]
