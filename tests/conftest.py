"""Shared fixtures and named tolerances (SI units)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data"

ATOL_EXACT_M = 1e-12        # algebraic identities on positions, m
ATOL_FLOAT32_M = 3e-7       # float32 rounding of positions up to ~5 m stored in mm, m


def all_c3d_files() -> list[Path]:
    return sorted(DATA.rglob("*.c3d"))


@pytest.fixture(scope="session")
def data_dir() -> Path:
    return DATA
