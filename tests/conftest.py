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
def lad_env(tmp_path, monkeypatch):
    """Point every configurable root at a per-test temporary folder."""
    monkeypatch.setenv("LAD_ROOT", str(tmp_path))
    monkeypatch.setenv("LAD_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("LAD_OUTPUT_DIR", str(tmp_path / "outputs"))
    return tmp_path
