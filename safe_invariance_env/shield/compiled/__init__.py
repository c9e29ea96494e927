"""The compiled shield backend: numba kernels (``kernels``) and their driver (``compiled_shield``).

Imported only when a shield runs ``backend="compiled"`` (importing it imports numba and
loads MuJoCo's shared library); see :mod:`safe_invariance_env.shield.backends`.
"""
