"""Train PPO on PandaHuman-v1 behind the invariance shield: ``python train.py --help``."""

import sys

from agents.train import main

if __name__ == "__main__":
    sys.exit(main())
