"""PandaHuman-v0's compiled env step: its buffers and the driver of ``env_substeps``.

:class:`PandaLoop` holds the arrays that ``envs.panda_kernels.env_substeps`` reads and
writes, runs an env step's physics steps in it, and does in Python what the kernel hands
back: the push process's next push, the human's next segments, and a shield step the
shield kernels leave to Python (:class:`~safe_invariance_env.wrappers.stepping.ShieldLoop`).
"""

from __future__ import annotations

from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

from safe_invariance_env.envs.human import MinimumJerkHuman
from safe_invariance_env.shield.backends import kernels_of
from safe_invariance_env.type_aliases import FloatArray
from safe_invariance_env.wrappers.loop_layout import LiveArrays, live_arrays, no_shield_arrays
from safe_invariance_env.wrappers.stepping import ShieldLoop

if TYPE_CHECKING:
    from safe_invariance_env.envs.panda_human import PandaHumanEnv

_PANDA_KERNELS = ("safe_invariance_env.envs.panda_kernels", "env_substeps")


class PandaLoop:
    """The compiled env step of ``env`` (see the module docstring)."""

    def __init__(self, env: PandaHumanEnv) -> None:
        self.env = env
        from safe_invariance_env.shield.compiled.compiled_shield import announce_compile

        k = kernels_of(*_PANDA_KERNELS)
        # It holds the shield kernels too: measured 46 s on a fresh cache at load ≈ 6 here.
        announce_compile(k.env_substeps, "the env step kernel", 45)
        m, spheres = env.model, env._radii.shape[0]
        L, R = k.L, k.R
        self._ints = np.zeros(len(L), dtype=np.int64)
        self._reals = np.zeros(len(R))
        self._ints[L.gravity] = env.config.gravity_compensation
        self._ints[L.measured] = env.config.pushes.measured
        self._reals[R.dt] = m.opt.timestep
        self._reals[R.table] = env.config.table_height
        self._action = np.zeros(m.nu)
        self._tau_nominal = np.zeros(m.nu)
        self._tau_external = np.zeros(m.nv)
        self._force = np.zeros(3)
        self._human = np.zeros((3, spheres, 3))
        self._segments = np.zeros((0, 8))
        self._no_shield = no_shield_arrays(m.nv, spheres)
        self._views_of = (0, 0, 0)

    def _env_arrays(self) -> tuple[np.ndarray, ...]:
        """The kernel's ``PandaArrays`` (made again for a new segment table or new MjData)."""
        env = self.env
        motors = env.joint_motors
        return kernels_of(*_PANDA_KERNELS).PandaArrays(  # type: ignore[no-any-return]
            action=self._action,
            tau_nominal=self._tau_nominal,
            tau_external=self._tau_external,
            push_force=self._force,
            jac=env._jac,
            segments=self._segments,
            offsets=np.asarray(env.config.human.offsets, dtype=np.float64),
            radii=env._radii,
            human=self._human,
            point_site=env._point_site,
            point_id=env._point_id,
            limits=env._limit_table,
            actuators=motors.actuators.astype(np.int64),
            gear=motors.gear,
            gravity_qpos=env._gravity_data.qpos,
            gravity_qvel=env._gravity_data.qvel,
        )

    def _views(self) -> tuple[np.ndarray, LiveArrays]:
        """(mjModel*, mjData*, scratch mjData*) and the live MjData arrays, made again
        whenever the MjData objects are new ones (a copied or unpickled env must not reach
        the old ones)."""
        env = self.env
        m, data, g = env.model, env.data, env._gravity_data
        key = (m._address, data._address, g._address)
        if self._views_of != key:
            self._handles = np.array(key, dtype=np.uint64)
            self._live = live_arrays(data)
            self._inputs = self._env_arrays()
            self._views_of = key
        return self._handles, self._live

    def run(self, ctrl: FloatArray, n_frames: int, shield_loop: ShieldLoop | None) -> None:
        """The env step's physics steps in ``envs.panda_kernels.env_substeps``."""
        env = self.env
        k = kernels_of(*_PANDA_KERNELS)
        ints, reals = self._ints, self._reals
        ints[k.L.substep], ints[k.L.phase], ints[k.L.frames] = 0, k.P_BEGIN, n_frames
        ints[k.L.shielded] = shield_loop is not None
        ints[k.L.violations] = ints[k.L.limit_violations] = 0
        ints[k.L.first_violation] = -1
        reals[k.R.time] = env.data.time
        reals[k.R.min_distance], reals[k.R.h_max], reals[k.R.human_time] = np.inf, -np.inf, np.nan
        self._action[:] = ctrl
        self._sync_push(k)
        self._sync_human(k)
        handles, live = self._views()
        shield = self._no_shield if shield_loop is None else shield_loop.begin()
        while (code := k.env_substeps(handles, live, ints, reals, self._inputs, shield)) != 0:
            t = float(reals[k.R.time])  # code: what Python must do first (Y_*; 0 = Y_DONE)
            assert env.pushes is not None and env.human is not None
            if code == k.Y_PUSH:
                env.pushes.force(t)  # draws the next push, as the Python loop would now
                self._sync_push(k)
            elif code == k.Y_HUMAN:
                env.human(t)  # extends the motion past t, as the Python loop would now
                self._sync_human(k)
            elif code == k.Y_HUMAN_NEXT:  # the exact chain's centres at t + Δt, likewise
                env.human(t + float(reals[k.R.dt]))
                self._sync_human(k)
            else:
                assert shield_loop is not None
                shield_loop.fallback(int(ints[k.L.substep]), t)
        substeps = env._substeps
        substeps.min_distance = float(reals[k.R.min_distance])
        substeps.h_max = float(reals[k.R.h_max])
        substeps.violations = int(ints[k.L.violations])
        substeps.limit_violations = int(ints[k.L.limit_violations])
        substeps.first_violation = int(ints[k.L.first_violation])
        substeps.tau_nominal = self._tau_nominal.copy()
        substeps.tau_applied = env.data.actuator_force.copy()
        env._push_force = self._force.copy()
        env._tau_ext = self._tau_external.copy()

    def _sync_push(self, k: ModuleType) -> None:
        """The push process's current push into the loop's buffers."""
        env = self.env
        pushes = env.pushes
        assert pushes is not None
        reals = self._reals
        # PushProcess keeps its current push in these (envs/pushes.py).
        reals[k.R.push_start], reals[k.R.push_end] = pushes._start, pushes._end
        reals[k.R.push_peak : k.R.push_peak + 3] = pushes._peak
        self._ints[k.L.push_body] = env._push_bodies[pushes.body]

    def _sync_human(self, k: ModuleType) -> None:
        """The human's segments into the loop's buffers (a new table: new env arrays)."""
        env = self.env
        assert isinstance(env.human, MinimumJerkHuman)
        table = env.human.segment_table()
        if table is not self._segments:
            self._segments = table
            self._inputs = self._env_arrays()
            self._ints[k.L.segment] = 0
        self._ints[k.L.segments] = table.shape[0]
