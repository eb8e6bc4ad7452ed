"""Shared fixtures. Real data lives in ../shared/data (never copied into the repo).

Tests that need it use the ``data_root`` fixture: it skips with a reason when the folder is
missing on a user's clone, and fails in CI (CI=true), where the data is always present.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from rigkit.datasets import find_data_root

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def data_root() -> Path:
    root = find_data_root(REPO)
    if root is None:
        if os.environ.get("CI"):
            pytest.fail("../shared/data is missing, but CI must run every real-data test")
        pytest.skip("../shared/data is not present (it comes with the dev setup, not the repo)")
    return root
