"""Evaluate policies shielded vs unshielded on PandaHuman-v1: ``python evaluate.py --help``."""

import sys

from agents.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
