"""Every compiled constraint type in the registry against its numpy rows.

The cases come from ``shield.compiled.registry.COMPILED_TYPES`` and each type's own
``example``: a type added to the registry is tested here without an edit of this file
(and fails here if it has no example or no kernels).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import safe_invariance_env  # noqa: F401  (registers the env)
from safe_invariance_env.constraints.base import Constraint, RowInputs

pytest.importorskip("numba")
registry = pytest.importorskip("safe_invariance_env.shield.compiled.registry")
kernels = pytest.importorskip("safe_invariance_env.shield.compiled.kernels")
from safe_invariance_env.shield import TorqueShield  # noqa: E402
from safe_invariance_env.shield.compiled.compiled_shield import write_state  # noqa: E402

ENV_ID = "SafeInvariance/PandaHuman-v0"
POINTS = ("link4", "link6", "hand", "ee")


@pytest.fixture(scope="module")
def panda():
    env = gym.make(ENV_ID).unwrapped
    env.reset(seed=3)
    yield env
    env.close()


def _example(kind: type[Constraint], env) -> Constraint:
    limits = env.limits
    return kind.example(POINTS, limits.position_lower, limits.position_upper)


def _compiled_shield(env, constraint: Constraint) -> TorqueShield:
    tau_max = env.limits.torque
    return TorqueShield(
        env.robot_model(), [constraint], tau_min=-tau_max, tau_max=tau_max, backend="compiled"
    )


def _states(env, shield, count: int, seed: int):
    rng = np.random.default_rng(seed)
    limits = env.limits
    for _ in range(count):
        q = rng.uniform(limits.position_lower, limits.position_upper)
        qdot = rng.uniform(-1.0, 1.0, 7) * limits.velocity
        yield shield.model.evaluate(q, qdot, shield.points)


def _close(ours: np.ndarray, theirs: np.ndarray, name: str) -> None:
    scale = 1.0 + np.abs(theirs).max(initial=0.0)
    assert np.abs(ours - theirs).max(initial=0.0) <= 1e-12 * scale, name


@pytest.mark.parametrize("kind", registry.COMPILED_TYPES, ids=lambda kind: kind.__name__)
def test_each_registered_type_writes_its_numpy_rows(panda, kind) -> None:
    """The type's rows kernel gives y, ẏ, c, ċ, d of its numpy ``rows`` at random states."""
    constraint = _example(kind, panda)
    assert registry.kind_of(constraint) == registry.COMPILED_TYPES.index(kind)
    shield = _compiled_shield(panda, constraint)
    compiled = shield._compiled
    assert compiled is not None and not compiled._python_blocks
    ws = compiled.ws
    active = 0
    for k, state in enumerate(_states(panda, shield, 40, seed=2)):
        t = 0.05 * k
        write_state(compiled._state, state, compiled.points)
        compiled._set_centers(t, compiled._centers)
        kernels.constraint_rows(ws.spec, ws.consts, ws.work)
        reference = constraint.rows(state, t)
        for name in ("y", "ydot", "d"):
            _close(ws.view(name), getattr(reference, name), name)
        _close(ws.view("c"), reference.c, "c")
        if reference.c_dot is not None:
            _close(ws.view("c_dot"), reference.c_dot, "c_dot")
        active += int((np.abs(reference.y) < 0.5).any())
    assert active > 0  # the example's rows were near their bounds somewhere


@pytest.mark.parametrize("kind", registry.COMPILED_TYPES, ids=lambda kind: kind.__name__)
def test_each_registered_type_writes_its_values(panda, kind) -> None:
    """The type's values kernel (the exact chain's y at a predicted state) gives the y of
    its numpy ``rows`` at that state."""
    constraint = _example(kind, panda)
    shield = _compiled_shield(panda, constraint)
    compiled = shield._compiled
    ws = compiled.ws
    for k, state in enumerate(_states(panda, shield, 20, seed=7)):
        t = 0.03 * k
        write_state(compiled._state, state, compiled.points)
        compiled._set_centers(t, compiled._centers)
        inputs = RowInputs(
            ws.view("q"), ws.view("qdot"), ws.view("positions"), ws.view("jacobians"),
            ws.view("jacobian_dots"), ws.view("jdot_qdot"), ws.view("centers"),
        )  # fmt: skip
        y = np.full(ws.rows, np.nan)
        registry.block_values(ws.spec, ws.consts, inputs, y)
        _close(y, constraint.rows(state, t).y, "y")


def test_every_registered_type_has_kernels_and_data(panda) -> None:
    for kind in registry.COMPILED_TYPES:
        assert kind.compiled_rows is not None, kind
        ints, values = _example(kind, panda).compiled_data({p: i for i, p in enumerate(POINTS)}, 0)
        assert all(isinstance(i, int) for i in ints) and all(isinstance(v, float) for v in values)


def test_a_subclass_of_a_compiled_type_runs_in_python(panda) -> None:
    """Exact types are registered: a subclass may change ``rows``."""
    kind = registry.COMPILED_TYPES[0]
    sub = type("Sub", (kind,), {})
    instance = sub.example(POINTS, panda.limits.position_lower, panda.limits.position_upper)
    assert registry.kind_of(instance) == registry.PYTHON_BLOCK
