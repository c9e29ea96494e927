"""safe_invariance_env: invariance control (Kimmel & Hirche, T-RO 2017) as a safety shield.

Layers, each importing only the ones before it:

1. :mod:`safe_invariance_env.core` — the math of invariance control (no simulator, no gym).
2. :mod:`safe_invariance_env.paper` — the paper's Examples 1–3 reproduced on the core.
"""

__version__ = "0.1.0"
