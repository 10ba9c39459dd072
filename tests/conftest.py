import os
from pathlib import Path

import jax
import pytest

jax.config.update("jax_enable_x64", True)

ROOT = Path(__file__).resolve().parents[1]


def kfs_dir() -> Path:
    return Path(os.environ.get("GRANJAX_KFS_DIR", ROOT.parent / "shared" / "data" / "kfs"))


@pytest.fixture(scope="session")
def kfs():
    """The Karlsruhe fine sand data: fail (not skip) in CI when it is missing."""
    d = kfs_dir()
    if not (d / "tests_meta.csv").exists():
        if os.environ.get("CI"):
            pytest.fail(f"GRANJAX_KFS_DIR={d} has no KFS data (tests_meta.csv); CI must provide it")
        pytest.skip(f"KFS data not found at {d}; set GRANJAX_KFS_DIR")
    return d
