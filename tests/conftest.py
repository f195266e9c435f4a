"""Shared fixtures: the real scenes of ../shared/data (skipped cleanly without it) and
the bundled sample_data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("ECTS_SHARED_DATA", REPO.parent / "shared" / "data"))
SAMPLE_DATA = REPO / "sample_data"


def shared_path(name: str) -> Path:
    """Path of a scene under ../shared/data, or skip the test when it is not there."""
    p = SHARED_DATA / name
    if not p.exists():
        pytest.skip(f"{p} not available (../shared/data exists on developer machines and CI only)")
    return p


@pytest.fixture
def shared():
    """``shared('vgg_dinosaur')`` -> Path, skipping when ../shared/data is absent."""
    return shared_path
