"""Gymnasium wrappers around any torque-controlled MuJoCo env: the shield and its accounting.

* :mod:`~safe_invariance_env.wrappers.invariance_shield` — :class:`InvarianceShield`, the
  shield at every physics step;
* :mod:`~safe_invariance_env.wrappers.stepping` — the one physics step
  (``mj_step1`` → torque filter → ``mj_step2``) and how a filter is installed;
* :mod:`~safe_invariance_env.wrappers.premises` — runtime monitors of the guarantee's premises;
* :mod:`~safe_invariance_env.wrappers.safety_monitor` — :class:`SafetyMonitor`, per-episode
  safety totals;
* :mod:`~safe_invariance_env.wrappers.safety_gymnasium` — :class:`SafetyGymnasiumStep`, the
  Safety-Gymnasium step ``(obs, reward, cost, terminated, truncated, info)``.
"""

from safe_invariance_env.wrappers.invariance_shield import InvarianceShield
from safe_invariance_env.wrappers.safety_gymnasium import SafetyGymnasiumStep
from safe_invariance_env.wrappers.safety_monitor import SafetyMonitor, SafetyTotals

__all__ = ["InvarianceShield", "SafetyGymnasiumStep", "SafetyMonitor", "SafetyTotals"]
