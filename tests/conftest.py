"""Make the test helpers importable and keep hypothesis deterministic in CI."""

import sys
from pathlib import Path

from hypothesis import settings

sys.path.insert(0, str(Path(__file__).parent))
settings.register_profile(
    "default", deadline=None, derandomize=True, database=None, print_blob=True
)
settings.load_profile("default")
