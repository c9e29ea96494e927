"""The MuJoCo pointers and arrays a compiled shield hands its kernels.

Kernels call MuJoCo's C functions with ``mjModel*`` and ``mjData*`` as integers; a copied
shield (deepcopy, pickle) holds new MjModel and MjData objects and must never call MuJoCo
with the old ones' pointers, so :class:`MujocoHandles` keys every cached pointer on the
objects' addresses and drops them when it is copied.
"""

from __future__ import annotations

import mujoco
import numpy as np

from safe_invariance_env.robots.mujoco_model import MujocoRobotModel


class MujocoHandles:
    """(mjModel*, mjData*) and the MjData arrays the kernels read, for the live data a
    shield is called with and for the scratch data of the exact-chain check."""

    def __init__(self, model: MujocoRobotModel) -> None:
        self.model = model
        self._forget()

    def _forget(self) -> None:
        self._data: mujoco.MjData | None = None
        self._live = np.zeros(2, dtype=np.uint64)
        self._mj: tuple[np.ndarray, ...] = ()
        self._scratch: mujoco.MjData | None = None
        self._scratch_handles = np.zeros(2, dtype=np.uint64)
        self._scratch_arrays: tuple[np.ndarray, ...] = ()

    def __getstate__(self) -> dict[str, object]:
        return {"model": self.model}

    def __setstate__(self, state: dict[str, object]) -> None:
        vars(self).update(state)
        self._forget()

    def live(self, data: mujoco.MjData) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """(mjModel*, mjData*) of ``data`` and its (qpos, qvel, qfrc_bias, qfrc_passive,
        site_xpos, xpos), made once per data."""
        model = self.model.model
        assert model is not None, "a MujocoRobotModel has its MjModel"
        model_address, data_address = model._address, data._address
        if (
            data is not self._data
            or self._live[0] != model_address
            or self._live[1] != data_address
        ):
            self._live[:] = (model_address, data_address)
            self._mj = (data.qpos, data.qvel, data.qfrc_bias, data.qfrc_passive, data.site_xpos,
                        data.xpos)  # fmt: skip
            self._data = data
        return self._live, self._mj

    def scratch(self) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """(mjModel*, scratch mjData*) and the scratch's (qpos, site_xpos, xpos) for the
        exact chain: a MjData made once per model, whose other degrees of freedom are those
        the model evaluates with (``live_data``'s if it has one), as
        ``MujocoRobotModel.evaluate``."""
        model = self.model.model
        assert model is not None, "a MujocoRobotModel has its MjModel"
        if self._scratch is None or self._scratch_handles[0] != model._address:
            self._scratch = mujoco.MjData(model)
            self._scratch_handles[:] = (model._address, self._scratch._address)
            scratch = self._scratch
            self._scratch_arrays = (scratch.qpos, scratch.site_xpos, scratch.xpos)
        if self.model.live_data is not None:
            self._scratch.qpos[:] = self.model.live_data.qpos
        return self._scratch_handles, self._scratch_arrays
