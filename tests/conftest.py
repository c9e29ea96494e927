"""Make the test helpers importable, keep hypothesis deterministic, render headless."""

import os
import sys
from pathlib import Path

from hypothesis import settings

# Headless rendering: EGL works with the machine's Mesa; osmesa needs libosmesa6.
os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).parent))
settings.register_profile(
    "default", deadline=None, derandomize=True, database=None, print_blob=True
)
settings.load_profile("default")
