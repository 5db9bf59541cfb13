"""The embedded language-driving world on highway-env: scenarios, sensors, expert, recorder, infractions.

Closed-loop API (contract C4): ``EmbeddedWorld(cfg)``, ``load_suite(name, seed)`` (a suite of ``conf/sim/suites.yaml``
or a benchmark track of ``conf/benchmark``), ``world.reset(route)``,
``world.step(control)``, ``world.route_record()``. The dataclasses live in :mod:`lad_drive.sim.types`, which does
not import highway-env/pygame; the world itself is imported lazily on first use.
"""

from __future__ import annotations

from typing import Any

from lad_drive.sim.types import Control, ModuleSpec, Observation, RouteSpec

__all__ = [
    "Control",
    "EmbeddedWorld",
    "ModuleSpec",
    "Observation",
    "RouteSpec",
    "load_sim_config",
    "load_suite",
]

_LAZY = {
    "EmbeddedWorld": ("lad_drive.sim.world", "EmbeddedWorld"),
    "load_suite": ("lad_drive.sim.benchmark", "load_routes"),  # suites, and the opt-in benchmark tracks
    "load_sim_config": ("lad_drive.sim.config", "load_sim_config"),
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        module_name, attr = _LAZY[name]
        return getattr(importlib.import_module(module_name), attr)
    raise AttributeError(f"module 'lad_drive.sim' has no attribute {name!r}")
