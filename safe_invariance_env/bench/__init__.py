"""What the shield costs: ``python -m safe_invariance_env.bench`` (see ``__main__``)."""
