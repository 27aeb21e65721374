"""Shared fixtures. Paths are relative to the repository root."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The read-only reference folder beside the repo (used by tests only, never at run time)."""
    return ROOT.parent / "shared"


def _hypothesis_profiles() -> None:
    """CI runs hypothesis derandomized (the same examples every run: a red build is reproducible)."""
    import os

    from hypothesis import settings

    settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
    if os.environ.get("CI"):
        settings.load_profile("ci")


_hypothesis_profiles()
