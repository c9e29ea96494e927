"""PandaHuman-v0's markers: what its scene draws but does not simulate.

The human's spheres, the goal and an arrow along the current push are mocap bodies (no
mass, no contacts); :class:`Markers` moves them to where the env's state says they are.
"""

from __future__ import annotations

import mujoco
import numpy as np

from safe_invariance_env.type_aliases import FloatArray

#: m: the push arrow's tip sits on the pushed link, its tail this far back along the force.
ARROW_LENGTH = 0.15


class Markers:
    """The mocap ids of the human's ``spheres`` spheres (bodies ``human0`` …), the goal and
    the push arrow of ``model``."""

    def __init__(self, model: mujoco.MjModel, spheres: int) -> None:
        self.model = model
        self.human = [model.body_mocapid[model.body(f"human{k}").id] for k in range(spheres)]
        self.goal = model.body_mocapid[model.body("goal").id]
        self.arrow = model.body_mocapid[model.body("push_arrow").id]
        self.arrow_geom = model.geom("push_arrow").id

    def place(
        self,
        data: mujoco.MjData,
        centers: FloatArray,
        goal: FloatArray,
        force: FloatArray,
        pushed_body: int | None,
    ) -> None:
        """The human's spheres at ``centers`` (S, 3), the goal at ``goal``, and the arrow
        along ``force`` (N) onto ``pushed_body`` (hidden when there is no push)."""
        for k, mocap in enumerate(self.human):
            data.mocap_pos[mocap] = centers[k]
        data.mocap_pos[self.goal] = goal
        magnitude = float(np.linalg.norm(force))
        self.model.geom_rgba[self.arrow_geom, 3] = 0.9 if magnitude > 0 else 0.0
        if magnitude > 0 and pushed_body is not None:
            data.mocap_pos[self.arrow] = data.xipos[pushed_body] - ARROW_LENGTH * force / magnitude
            quat = np.empty(4)
            mujoco.mju_quatZ2Vec(quat, force / magnitude)
            data.mocap_quat[self.arrow] = quat
