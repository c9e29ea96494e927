"""Train PPO behind the invariance shield (arrives with the train/evaluate issue).

Until then this script only says so; the current main job is the paper reproduction:
``python -m safe_invariance_env.paper``.
"""

import sys

if __name__ == "__main__":
    sys.exit(
        "train.py: PPO training is not implemented yet (needs the PandaHuman env and the "
        "shield). Run `python -m safe_invariance_env.paper` for the current demo."
    )
