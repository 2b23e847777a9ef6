"""Fixtures every test folder sees. Shared helper functions live in tests/helpers.py, not here."""

from pathlib import Path

import pytest
from helpers import SHARED_DATA


@pytest.fixture(scope="session")
def embedded_session():
    from retarget_lab.data.embedded import make_session

    return make_session(seed=0)


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared third-party data not found at {SHARED_DATA}")
    return SHARED_DATA
