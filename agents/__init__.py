"""What learns and acts behind the shield: PPO training, trained policies, sweeps, and the
command lines of ``train.py`` and ``evaluate.py``.

The library (``safe_invariance_env``) holds the shield, the envs, the evaluation functions
and the nominal controllers that attack the shield in its own studies (zero, random,
bang-bang, adversarial, unstable, an untrained policy, the paper's impedance controller);
it imports nothing from here. What is here uses the library as any user's code would.

Not installed into site-packages: ``agents`` is a common top-level name in RL projects, and
a second package of that name on a user's path would shadow or be shadowed by this one.
It is run from the repository root (``python train.py``, ``python -m agents.sweep``), where
the root is on ``sys.path``; pytest adds the root as well (``pythonpath`` in
``pyproject.toml``).
"""
