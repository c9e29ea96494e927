"""The ``ray`` backend on a local Ray of 2 CPUs (one per session: ``local_ray``); skipped
when the ``ray`` extra is not installed."""

from __future__ import annotations

import csv
import json

import pytest
import yaml
from test_execution import SHORT_ENV
from test_sweep import TINY

import agents.evaluate as evaluate
from agents.sweep.__main__ import main as sweep_main
from safe_invariance_env.errors import JobsFailedError
from safe_invariance_env.evaluation.study import StudyJob, describe_study_job, run_study_job
from safe_invariance_env.execution import Backend, run_jobs

pytest.importorskip("ray")
RAY = Backend("ray", 2)


def test_evaluate_on_ray_writes_the_json_of_the_local_backend(local_ray, tmp_path) -> None:
    env_config = tmp_path / "env.yaml"
    env_config.write_text(yaml.safe_dump(SHORT_ENV))
    payloads = {}
    for backend in ("local", "ray"):
        out = tmp_path / f"{backend}.json"
        argv = ["--policy", "zero", "random", "--episodes", "2", "--env-config", str(env_config)]
        assert evaluate.main([*argv, "--backend", backend, "--json", str(out)]) == 0
        payloads[backend] = json.loads(out.read_text())
        assert payloads[backend].pop("run_dependent")["backend"] == backend
    assert payloads["ray"] == payloads["local"]


def test_study_jobs_on_ray_give_the_local_episodes_and_a_failure_keeps_the_others(local_ray):
    # adversarial and untrained PPO episodes (cut early in paper mode), and a bad mode
    jobs = [StudyJob("paper", (3,)), StudyJob("no-such-mode", (0,)), StudyJob("paper", (5,))]
    with pytest.raises(JobsFailedError) as caught:
        run_jobs(run_study_job, jobs, RAY, describe_study_job)
    [(job, error)] = caught.value.failures
    assert job == "study mode no-such-mode, seeds 0"
    assert "mode" in error
    on_ray = caught.value.results
    assert on_ray[1] is None
    assert [on_ray[0], on_ray[2]] == run_jobs(run_study_job, jobs[::2], Backend("local", 1))


def test_a_two_trial_sweep_on_ray_tune_writes_its_table(local_ray, tmp_path) -> None:
    path = tmp_path / "sweep.yaml"
    sweep = {"name": "tune", "set": TINY, "parameters": {"ppo.learning_rate": [1e-4, 1e-3]}}
    path.write_text(yaml.safe_dump({**sweep, "seeds": [0], "evaluation_episodes": 1}))
    assert sweep_main([str(path), "--runs-dir", str(tmp_path / "runs"), "--backend", "ray"]) == 0
    folder = tmp_path / "runs" / "tune"
    with (folder / "trials.csv").open() as file:
        trials = [row["trial"] for row in csv.DictReader(file)]
    assert trials == ["learning_rate-0.0001_seed-0", "learning_rate-0.001_seed-0"]
    assert all((folder / trial / "model.zip").is_file() for trial in trials)
    assert (folder / "tune").is_dir()  # Tune's own result storage
    assert (folder / "trials.png").is_file()
