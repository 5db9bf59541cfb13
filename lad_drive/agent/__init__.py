"""Closed-loop agent shared by the embedded world and CARLA: frame buffer, PID controllers, adapters."""

from __future__ import annotations

from typing import Any

__all__ = ["FrameBuffer", "LADDriveAgent", "WaypointController", "build_agent", "load_agent_config"]

# Lazy, so importing the package (e.g. for the PID alone) does not pull in torch-heavy modules.
_LAZY = {
    "FrameBuffer": ("lad_drive.agent.frame_buffer", "FrameBuffer"),
    "LADDriveAgent": ("lad_drive.agent.agent", "LADDriveAgent"),
    "WaypointController": ("lad_drive.agent.pid", "WaypointController"),
    "build_agent": ("lad_drive.agent.loading", "build_agent"),
    "load_agent_config": ("lad_drive.agent.config", "load_agent_config"),
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        module_name, attr = _LAZY[name]
        return getattr(importlib.import_module(module_name), attr)
    raise AttributeError(f"module 'lad_drive.agent' has no attribute {name!r}")
