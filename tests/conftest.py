import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# The workspace's raw third-party files (OBJ rig, CSV take); RETARGET_LAB_SHARED=EMPTY_DIR hides them, as on a fresh
# clone: the packed rig (data.rig_asset) is all the rig tests need, only comparisons with the raw files skip.
SHARED_DATA = Path(os.environ.get("RETARGET_LAB_SHARED") or ROOT.parent / "shared") / "data"
BIN = Path(sys.executable).parent


def run_cli(*args: str, cwd: Path | None = None, env: dict | None = None, timeout: float = 300):
    """Run one of the project's console scripts as a user would, returning the CompletedProcess."""
    full_env = {**os.environ, "PYTHONPATH": str(ROOT / "tests" / "fixtures"), **(env or {})}
    full_env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run(
        [str(BIN / args[0]), *args[1:]],
        cwd=cwd or ROOT,
        env=full_env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture(scope="session")
def embedded_session():
    from retarget_lab.data.embedded import make_session

    return make_session(seed=0)


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared third-party data not found at {SHARED_DATA}")
    return SHARED_DATA
