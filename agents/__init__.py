"""Nominal controllers (impedance, random, adversarial, trained SB3 policies).

Empty until the agents issue lands; the math core is usable on its own meanwhile
(:mod:`safe_invariance_env.core`).
"""
