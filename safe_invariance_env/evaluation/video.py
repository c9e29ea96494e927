"""One episode of an evaluation job rendered to a GIF or an MP4."""

from __future__ import annotations

import os
from pathlib import Path

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from safe_invariance_env.core.validation import InvalidInputError
from safe_invariance_env.evaluation.episodes import Job, controller_for


def _frame(env: gym.Env) -> NDArray[np.uint8]:
    """The env's picture now, (height, width, 3) RGB (render_mode ``"rgb_array"``)."""
    frame = env.render()
    assert isinstance(frame, np.ndarray)
    return frame


def write_video(job: Job, path: Path, fps: int = 25, progress: bool = True) -> None:
    """Render one episode of ``job`` to a GIF (Pillow) or MP4 (imageio's ffmpeg), with a
    progress bar over its env steps."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from tqdm import tqdm

    from safe_invariance_env.envs.factory import make_env
    from safe_invariance_env.envs.panda_human import PandaHumanEnv

    env = make_env(
        job.env_options, {**job.shield_options, "enabled": job.shielded}, 0.0, "rgb_array"
    )
    controller = controller_for(job, env)
    base = env.unwrapped
    assert isinstance(base, PandaHumanEnv)
    every = max(1, round(1.0 / (fps * base.dt)))
    obs, _ = env.reset(seed=job.seeds[0])
    steps = round(base.config.episode_seconds / base.dt)
    bar = tqdm(total=steps, desc=f"video {job.policy}", unit="step", disable=not progress)
    frames, step, done = [_frame(env)], 0, False
    while not done:
        obs, _, terminated, truncated, _ = env.step(controller(obs))
        done = terminated or truncated
        step += 1
        bar.update()
        if step % every == 0:
            frames.append(_frame(env))
    bar.close()
    env.close()
    if path.suffix.lower() == ".gif":
        from PIL import Image

        images = [Image.fromarray(frame) for frame in frames]
        images[0].save(path, save_all=True, append_images=images[1:], duration=1000 // fps, loop=0)
    else:
        try:
            import imageio.v3 as iio

            iio.imwrite(path, np.stack(frames), fps=fps)
        except Exception as error:  # the plugin, not our data, failed
            reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error)
            raise InvalidInputError(
                f"--video {path}: cannot write {path.suffix} here ({reason}); use a .gif path"
            ) from None
