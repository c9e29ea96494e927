"""Nominal controllers for the Remark 6 tests: each maps (env, obs, rng) to an action in [-1, 1].

They are the study's (:mod:`safe_invariance_env.evaluation.study`), so the default tests
and the long study run the same controllers.
"""

from safe_invariance_env.evaluation.study import CONTROLLERS, Controller, untrained_ppo

__all__ = ["CONTROLLERS", "Controller", "untrained_ppo"]
