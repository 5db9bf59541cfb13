"""Shared fixtures. Tests never touch the network, the user's home or the repo's outputs/ folder."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")


@pytest.fixture
def lad_env(tmp_path, lad_roots):
    """Point every configurable root at a per-test temporary folder."""
    lad_roots(tmp_path, tmp_path / "outputs")
    return tmp_path


@pytest.fixture
def lad_roots(monkeypatch):
    """``lad_roots(root, outputs=None)``: LAD_ROOT = root, LAD_DATA_DIR = root/data and, when given,
    LAD_OUTPUT_DIR = outputs — for tests that reuse a data root a module fixture already built."""

    def point(root, outputs=None):
        monkeypatch.setenv("LAD_ROOT", str(root))
        monkeypatch.setenv("LAD_DATA_DIR", str(root / "data"))
        if outputs is not None:
            monkeypatch.setenv("LAD_OUTPUT_DIR", str(outputs))

    return point
