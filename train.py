"""Train PPO on PandaHuman-v0 behind the invariance shield: ``python train.py --help``."""

import sys

from safe_invariance_env.scripts.train import main

if __name__ == "__main__":
    sys.exit(main())
