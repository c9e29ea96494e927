"""safe_invariance_env: invariance control (Kimmel & Hirche, T-RO 2017) as a safety shield.

Layers, each importing only the ones before it (``tests/test_layers.py`` checks this):

0. :mod:`safe_invariance_env.errors` — :class:`SafeInvarianceError` and every exception under
   it; :mod:`safe_invariance_env.type_aliases` — ``FloatArray`` and the other array types.
1. :mod:`safe_invariance_env.core` — the math of invariance control (no simulator, no gym).
2. :mod:`safe_invariance_env.robots` — robot models (MuJoCo, Pinocchio) and the Panda.
3. :mod:`safe_invariance_env.constraints` — constraint rows y, ẏ, a, b, each with its γ.
4. :mod:`safe_invariance_env.shield` — :class:`TorqueShield`: model + constraints + core → τ_c.
5. :mod:`safe_invariance_env.envs` — ``SafeInvariance/PandaHuman-v0``, the
   :class:`InvarianceShield` and ``SafetyMonitor`` Gymnasium wrappers.
6. :mod:`safe_invariance_env.controllers` — nominal controllers (impedance (7), random, …, SB3).
7. :mod:`safe_invariance_env.cli.config` — YAML configs with checked overrides.
8. :mod:`safe_invariance_env.evaluation` — policies shielded vs unshielded: rows, table, plots.
9. :mod:`agents.training` — PPO behind the shield.
10. :mod:`safe_invariance_env.scripts` — the command lines ``train.py``, ``evaluate.py``.

:mod:`safe_invariance_env.paper` reproduces the paper's Examples 1–3 on the core;
:mod:`safe_invariance_env.bench` measures what the shield costs;
``python -m safe_invariance_env`` lists the environments and these commands.
Importing the package registers the environments.
"""

import gymnasium

__version__ = "0.2.0"

from safe_invariance_env.errors import (
    ClosedShieldError,
    ConfigError,
    InfeasibleProblemError,
    InvalidInputError,
    InvalidTypeError,
    JobsFailedError,
    MissingFileError,
    ResetNeededError,
    SafeInvarianceError,
    SolverNotFoundError,
    UnknownNameError,
)
from safe_invariance_env.wrappers.invariance_shield import InvarianceShield

__all__ = [
    "ClosedShieldError",
    "ConfigError",
    "InfeasibleProblemError",
    "InvalidInputError",
    "InvalidTypeError",
    "InvarianceShield",
    "JobsFailedError",
    "MissingFileError",
    "ResetNeededError",
    "SafeInvarianceError",
    "SolverNotFoundError",
    "UnknownNameError",
]

for _version, _entry in (("v0", "PandaHumanEnv"), ("v1", "PandaHumanV1Env")):
    if f"SafeInvariance/PandaHuman-{_version}" not in gymnasium.registry:
        gymnasium.register(
            id=f"SafeInvariance/PandaHuman-{_version}",
            entry_point=f"safe_invariance_env.envs.panda_human:{_entry}",
            disable_env_checker=False,
        )
