"""Controllers by name, and trained Stable-Baselines3 models as controllers."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike, NDArray

from safe_invariance_env.controllers.nominal import (
    AdversarialController,
    ImpedanceController,
    NominalController,
    RandomController,
    ZeroController,
)
from safe_invariance_env.errors import InvalidInputError, MissingFileError
from safe_invariance_env.type_aliases import FloatArray

CONTROLLERS: dict[str, type[NominalController]] = {
    "impedance": ImpedanceController,
    "zero": ZeroController,
    "random": RandomController,
    "adversarial": AdversarialController,
}


def normalization_path(model_path: str | Path) -> Path:
    """Where training saved the ``VecNormalize`` statistics of a model file:
    ``vecnormalize.pkl`` beside ``model.zip``, ``ppo_vecnormalize_<N>_steps.pkl`` beside the
    checkpoint ``ppo_<N>_steps.zip`` (SB3's ``CheckpointCallback`` names)."""
    file = Path(model_path)
    match = re.fullmatch(r"(.+)_(\d+_steps)\.zip", file.name)
    if match:
        return file.with_name(f"{match.group(1)}_vecnormalize_{match.group(2)}.pkl")
    return file.with_name("vecnormalize.pkl")


class _Spaces(gym.Env):
    """An env that only has spaces: what ``VecNormalize.load`` needs to wrap."""

    def __init__(self, observation_space: gym.Space, action_space: gym.Space) -> None:
        self.observation_space, self.action_space = observation_space, action_space


class SB3Policy(NominalController):
    """A trained SB3 model (``model.zip``) behind the controller interface.

    ``policy(obs)`` is the deterministic action; ``predict`` is the model's own. If training
    saved ``VecNormalize`` statistics beside the model (:func:`normalization_path`), both
    normalise the observation with them first, frozen (as SB3 evaluates such a model).
    """

    def __init__(self, path: str | Path, env: gym.Env | None = None) -> None:
        from safe_invariance_env.controllers.lagrangian import load_sb3_model

        file = Path(path)
        if file.is_dir():
            file = file / "model.zip"
        if not file.is_file():
            raise MissingFileError(f"trained model not found: {file}")
        if not zipfile.is_zipfile(file):
            raise InvalidInputError(f"{file}: not an SB3 model file (expected a .zip archive)")
        try:
            self.model = load_sb3_model(file, device="cpu")  # PPO or PPO-Lagrangian
        except (KeyError, ValueError, RuntimeError, zipfile.BadZipFile) as error:
            raise InvalidInputError(f"{file}: cannot load as an SB3 PPO model ({error})") from None
        self.path = file
        if env is not None:
            check_spaces(self.model, env, file)
        self.normalization = _load_normalization(self.model, normalization_path(file))

    def normalize(self, observation: ArrayLike) -> NDArray[np.float32]:
        """The observation as the policy saw it in training (unchanged without statistics)."""
        obs = np.asarray(observation, dtype=np.float32)
        if self.normalization is None:
            return obs
        return self.normalization.normalize_obs(obs).astype(np.float32)

    def act(self, obs: FloatArray) -> FloatArray:
        action, _ = self.model.predict(self.normalize(obs), deterministic=True)
        return np.asarray(action, dtype=np.float64)

    def predict(
        self,
        observation: ArrayLike,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        return self.model.predict(self.normalize(observation), state, episode_start, deterministic)

    def __repr__(self) -> str:
        return f"SB3Policy({str(self.path)!r})"


def _load_normalization(model: Any, path: Path) -> Any:
    """The frozen ``VecNormalize`` saved at ``path`` (no updates, no reward scaling), or None."""
    if not path.is_file():
        return None
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    spaces = DummyVecEnv([lambda: _Spaces(model.observation_space, model.action_space)])
    normalization = VecNormalize.load(str(path), spaces)
    normalization.training = False
    normalization.norm_reward = False
    return normalization


def check_spaces(model: Any, env: gym.Env, file: Path) -> None:
    """Raise if ``model`` was trained on other observation or action spaces than ``env``'s."""
    for kind in ("observation_space", "action_space"):
        trained, current = getattr(model, kind), getattr(env, kind)
        if trained.shape != current.shape or not isinstance(trained, type(current)):
            raise InvalidInputError(
                f"{file}: model was trained for {kind} {trained} but the env has {current} "
                "(a model of another env or env configuration)"
            )


def make_controller(spec: str, env: gym.Env | None = None, **options: Any) -> NominalController:
    """A controller from a name (``impedance``, ``zero``, ``random``, ``adversarial``) or a
    trained model (``ppo:PATH``, a ``.zip`` path or a ``runs/<name>`` folder)."""
    if spec in CONTROLLERS:
        return CONTROLLERS[spec](**options)
    path = spec.removeprefix("ppo:")
    if spec.startswith("ppo:") or path.endswith(".zip") or Path(path).is_dir():
        return SB3Policy(path, env)
    raise InvalidInputError(
        f"unknown policy {spec!r}; expected one of {sorted(CONTROLLERS)}, 'ppo:PATH', a .zip "
        "model or a runs/<name> folder"
    )
