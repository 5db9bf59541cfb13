"""Benchmark tracks (conf/benchmark): LangAuto's route counts, route ids that do not depend on a run's seed (so runs
of different model seeds pair route by route), routes that are the length suites' drawn with the track's seed."""

from __future__ import annotations

import dataclasses

import pytest

from lad_drive.errors import ConfigError
from lad_drive.sim import load_suite
from lad_drive.sim.benchmark import load_benchmark_config, load_track
from lad_drive.sim.suites import make_route


@pytest.mark.parametrize(("track", "base", "count"), [("langauto_tiny", "tiny", 16), ("langauto_short", "short", 16),
                                                      ("langauto_long", "long", 32)])
def test_langauto_sized_tracks(track, base, count):
    bench = load_benchmark_config()
    routes = load_suite(track, seed=42)
    assert len(routes) == count  # LMDrive's benchmark_{tiny,short,long}.xml
    assert [r.route_id for r in routes] == [f"{track}_v{bench.version}_{i:04d}" for i in range(count)]
    assert [r.route_id for r in load_suite(track, seed=7, num_routes=2)] == [r.route_id for r in routes[:2]]
    for i in (0, count - 1):  # the base suite's route, drawn with the track's seed, renamed
        assert dataclasses.replace(routes[i], route_id="", suite="") == \
            dataclasses.replace(make_route(base, int(bench.seed), i), route_id="", suite="")


def test_a_new_version_or_seed_is_a_new_list_of_routes():
    v2 = load_track("langauto_tiny", num_routes=1, bench=load_benchmark_config(overrides={"version": 2}))
    assert v2[0].route_id == "langauto_tiny_v2_0000"
    other = load_track("langauto_tiny", num_routes=1, bench=load_benchmark_config(overrides={"seed": 1}))
    assert other[0].modules != load_suite("langauto_tiny", num_routes=1)[0].modules


def test_an_unknown_suite_or_track_is_a_config_error():
    with pytest.raises(ConfigError, match="unknown suite"):
        load_suite("langauto_huge")
