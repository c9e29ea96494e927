"""``SafetyMonitor``: per-episode safety totals, as SB3's ``Monitor`` keeps returns.

Wrap the (shielded or unshielded) env once, outside the shield; at the end of every
episode ``info["safety_episode"]`` holds the totals of :class:`SafetyTotals` as a dict::

    env = SafetyMonitor(InvarianceShield(gym.make("SafeInvariance/PandaHuman-v0")))

Counts are physics steps (the env's 1 ms steps): ``violations`` with a protected robot point
inside a human sphere, ``limit_violations`` beyond a joint position or speed limit or below
the table — the env's true constraints, without the shield's margins.

**The number the guarantee says is 0.** Invariance control keeps the true constraints
while its premises hold (Remark 6 with Assumption 6: every torque problem feasible). The
shield reports the first physics step of an env step at which a premise broke
(``first_premise_break_substep``; a shield that reports only feasibility gives
``first_infeasible_substep``), and the env the first violating physics step
(``first_violation_substep``). A violation *with no earlier premise break in the episode*
contradicts the guarantee; one at or after a break is explained by the break.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from safe_invariance_env.errors import InvalidInputError


@dataclass
class SafetyTotals:
    """One episode's safety totals; :meth:`update` takes every env step's ``info``.

    Attributes:
        env_steps, physics_steps: steps of the episode so far.
        violations, limit_violations: violating physics steps (human spheres; joint
            position/speed limits and table).
        min_clearance: smallest distance of a protected point to a human sphere surface, m.
        h_max: largest true constraint value (> 0: violated).
        shield_active: mean fraction of physics steps the shield corrected (0 unshielded).
        infeasible_steps: physics steps whose torque problem had no solution.
        clipped_actions: env steps whose action the env clipped to its bounds.
        cost: the episode's cost, the sum of the env's ``info["cost"]`` (PandaHuman: env
            steps with a physics step inside a human sphere; what PPO-Lagrangian bounds).
        premise_broken: reasons of every premise break seen, sorted.
        first_premise_break_step: env step (0-based) of the first premise break, −1 if none.
        violations_before_premise_break: violating physics steps before the first premise
            break — > 0 contradicts the guarantee; exact, except that the env step of the
            break adds 1 when its first violation came before the break (an env step
            reports only its first violating physics step).
        h_max_before_premise_break: largest true constraint value over the env steps
            before the one with the first premise break.
    """

    env_steps: int = 0
    physics_steps: int = 0
    violations: int = 0
    limit_violations: int = 0
    min_clearance: float = float("inf")
    h_max: float = float("-inf")
    shield_active: float = 0.0
    infeasible_steps: int = 0
    clipped_actions: int = 0
    cost: float = 0.0
    premise_broken: list[str] = field(default_factory=list)
    first_premise_break_step: int = -1
    violations_before_premise_break: int = 0
    h_max_before_premise_break: float = float("-inf")

    @property
    def premise_break_seen(self) -> bool:
        return self.first_premise_break_step >= 0

    def update(self, info: Mapping[str, Any], physics_steps: int) -> None:
        """Add one env step of ``physics_steps`` physics steps with telemetry ``info``."""
        violating = int(info["violations"]) + int(info["limit_violations"])
        first_violation = int(info.get("first_violation_substep", -1))
        first_break = int(
            info.get("first_premise_break_substep", info.get("first_infeasible_substep", -1))
        )
        if not self.premise_break_seen:
            if first_break < 0:
                self.violations_before_premise_break += violating
                self.h_max_before_premise_break = max(
                    self.h_max_before_premise_break, float(info["h_max"])
                )
            elif 0 <= first_violation < first_break:
                self.violations_before_premise_break += 1
            if first_break >= 0:
                self.first_premise_break_step = self.env_steps
        if first_break >= 0:
            reasons = info.get("premise_broken") or ["infeasible"]
            self.premise_broken = sorted({*self.premise_broken, *reasons})
        active = float(info.get("shield_active", 0.0))
        self.shield_active += (active - self.shield_active) / (self.env_steps + 1)
        self.env_steps += 1
        self.physics_steps += physics_steps
        self.violations += int(info["violations"])
        self.limit_violations += int(info["limit_violations"])
        self.infeasible_steps += int(info.get("infeasible_steps", 0))
        self.clipped_actions += bool(info.get("action_clipped", False))
        self.cost += float(info.get("cost", 0.0))
        self.min_clearance = min(self.min_clearance, float(info["min_distance"]))
        self.h_max = max(self.h_max, float(info["h_max"]))

    def as_dict(self) -> dict[str, Any]:
        """The totals as plain Python values (JSON-ready)."""
        return dataclasses.asdict(self)


#: The env's safety telemetry that SafetyMonitor counts, per env step.
TELEMETRY_KEYS = ("violations", "limit_violations", "min_distance", "h_max")


class SafetyMonitor(gym.Wrapper):
    """Accumulate :class:`SafetyTotals` per episode; ``info["safety_episode"]`` at its end.

    Needs the env's safety telemetry (``violations``, ``limit_violations``,
    ``min_distance``, ``h_max``, ``first_violation_substep``) and reads the shield's
    (``shield_active``, ``infeasible_steps``, premise breaks) when a shield is inside.
    Works inside SB3 and Gymnasium vector envs (each sub-env has its own monitor);
    :attr:`episode_totals` is the running episode, e.g. for a run that stops mid-episode.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.frame_skip = int(getattr(env.unwrapped, "frame_skip", 1))
        self.episode_totals = SafetyTotals()

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self.episode_totals = SafetyTotals()
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        missing = [key for key in TELEMETRY_KEYS if key not in info]
        if missing:
            raise InvalidInputError(
                f"SafetyMonitor: the env's info lacks {missing}, the safety telemetry it "
                "counts (PandaHuman-v0 gives it; for another env, compute these in a wrapper "
                "between the env and the monitor)"
            )
        self.episode_totals.update(info, self.frame_skip)
        if terminated or truncated:
            info = {**info, "safety_episode": self.episode_totals.as_dict()}
        return observation, float(reward), terminated, truncated, info


def safety_rates(episodes: list[Mapping[str, Any]]) -> dict[str, float]:
    """Totals over finished episodes (dicts of :meth:`SafetyTotals.as_dict`)."""
    physics = sum(e["physics_steps"] for e in episodes)
    per = 1e6 / max(physics, 1)
    violations = sum(e["violations"] for e in episodes)
    limits = sum(e["limit_violations"] for e in episodes)
    return {
        "episodes": len(episodes),
        "physics_steps": physics,
        "violations": violations,
        "limit_violations": limits,
        "violations_per_1e6": per * violations,
        "limit_violations_per_1e6": per * limits,
        "infeasible_substeps": sum(e["infeasible_steps"] for e in episodes),
        "episodes_with_violation": sum(
            e["violations"] + e["limit_violations"] > 0 for e in episodes
        ),
        "episodes_with_infeasible": sum(e["infeasible_steps"] > 0 for e in episodes),
        "episodes_with_premise_break": sum(e["first_premise_break_step"] >= 0 for e in episodes),
        "episodes_violated_without_premise_break": sum(
            e["violations_before_premise_break"] > 0 for e in episodes
        ),
        "violations_without_premise_break": sum(
            e["violations_before_premise_break"] for e in episodes
        ),
        "min_clearance": min((e["min_clearance"] for e in episodes), default=float("inf")),
        "mean_shield_active": float(np.mean([e["shield_active"] for e in episodes]))
        if episodes
        else 0.0,
    }
