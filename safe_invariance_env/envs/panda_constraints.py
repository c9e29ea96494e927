"""PandaHuman-v0's default shield constraints (``PandaHumanEnv.shield_constraints``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from safe_invariance_env.constraints import (
    HalfSpaces,
    InsideCylinder,
    JointPositionLimits,
    JointVelocityLimits,
    MovingSpheres,
)
from safe_invariance_env.constraints.base import Constraint
from safe_invariance_env.errors import InvalidInputError

if TYPE_CHECKING:
    from safe_invariance_env.envs.panda_human import PandaHumanEnv

#: γ (m/s²) of the retreat rows: at the cylinder's edge, braking link 3 or 4 at |γ| takes
#: joint 2 ≈ |γ| / (0.316 m · cos q₂) ≈ 5 |γ| rad/s² on top of gravity, Coriolis torque and
#: a push (docs/guarantee.md §5, "The retreat cylinder's torque budget").
RETREAT_GAMMA = -0.5


def panda_shield_constraints(
    env: PandaHumanEnv, margin: float = 1e-3, joint_margin: float = 0.02, speed_margin: float = 0.01
) -> list[Constraint]:
    """Default shield constraints: human spheres, table, joint and speed limits, and the
    retreat cylinder.

    The human's spheres never enter the vertical cylinder of radius
    ``human.keep_out_radius`` around the base axis (:class:`MinimumJerkHuman` draws its
    segments so; declared to the premise monitor as ``free_cylinder``). The
    ``retreat_points`` (links 3 and 4: the upper arm, slower than the human in most
    directions, docs/guarantee.md §5) are kept inside that cylinder, shrunk by
    ``margin``, instead of outside the spheres: inside it a point is at least
    ``margin`` from every sphere, so those points need no sphere rows — and no
    evasion.

    ``margin`` (m) enlarges the spheres and raises the table; ``joint_margin`` (rad)
    keeps the arm off MuJoCo's joint stops, whose forces the shield would not know
    (the joint rows know the stops: an infeasible step's fallback plans with a joint
    that reached one held there). The joint position rows keep ``shield_joint_room``
    more as a preference (``preferred``): a human sphere that pins the arm against
    them gets the room up to the limits less ``joint_margin`` to evade in, instead of
    an infeasible step (docs/guarantee.md §5). The joint speed rows sit at the limits less
    ``speed_margin`` (rad/s, so that round-off at a row does not count as a breach of
    the true limit), and keep ``shield_speed_fraction`` of them as a preference
    (``preferred_limit``): Coriolis torque grows with the square of the speeds, and at
    the full limits it leaves joint 2 too little torque to brake at the cylinder's edge
    against gravity and a push (docs/guarantee.md §5); where keeping the preference
    would leave no torque for the other rows, the fallback relaxes the speed rows to
    the limits, and the step is feasible if they and every other row hold.
    """
    config = env.config
    points = config.protected_points
    retreat = config.retreat_points or ()
    limits = env.limits
    free_radius = config.human.keep_out_radius - margin
    if retreat and free_radius <= 0.0:
        raise InvalidInputError(
            f"margin: the retreat cylinder's radius human.keep_out_radius − margin must be "
            f"> 0 m; got {config.human.keep_out_radius} − {margin}"
        )
    retreat_rows = (
        [InsideCylinder(retreat, free_radius, gamma=RETREAT_GAMMA, priority="keep_out")]
        if retreat
        else []
    )
    return [
        MovingSpheres(
            [p for p in points if p not in retreat],
            env.human_state,
            env._radii + margin,
            max_speed=config.human.peak_speed,
            max_acceleration=config.human.max_acceleration,
            free_cylinder=(0.0, 0.0, free_radius) if retreat else None,
        ),
        *retreat_rows,
        HalfSpaces(points, [0.0, 0.0, -1.0], -(config.table_height + margin)),
        JointPositionLimits(
            limits.position_lower + joint_margin,
            limits.position_upper - joint_margin,
            limits.names,
            stops=(limits.position_lower, limits.position_upper),
            preferred=(
                limits.position_lower + joint_margin + config.shield_joint_room,
                limits.position_upper - joint_margin - config.shield_joint_room,
            ),
        ),
        # No actuator_limit: MuJoCo's motors have none, and the fallback's order puts
        # the human before the joint speeds (docs/guarantee.md §5).
        JointVelocityLimits(
            limits.velocity - speed_margin,
            limits.names,
            preferred_limit=config.shield_speed_fraction * limits.velocity - speed_margin,
        ),
    ]
