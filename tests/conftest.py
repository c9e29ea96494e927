"""Make the test helpers importable, keep hypothesis deterministic, render headless."""

import os
import sys
from pathlib import Path

import pytest
from hypothesis import settings

# Headless rendering: EGL works with the machine's Mesa; osmesa needs libosmesa6.
os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).parent))
settings.register_profile(
    "default", deadline=None, derandomize=True, database=None, print_blob=True
)
settings.load_profile("default")


@pytest.fixture(scope="session")
def local_ray():
    """One local Ray of 2 CPUs for the whole session (the tests using it are skipped when
    the ``ray`` extra is not installed)."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
    yield ray
    ray.shutdown()
