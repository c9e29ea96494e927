"""The execution backends, evaluation and the study on the local backend (no Ray needed)."""

from __future__ import annotations

import sys

import pytest

from safe_invariance_env.cli.study import main as study_main
from safe_invariance_env.errors import ConfigError, JobsFailedError, UnknownNameError
from safe_invariance_env.evaluation import evaluate
from safe_invariance_env.evaluation import study as study_module
from safe_invariance_env.evaluation.study import StudyEpisode, StudyJob, run_study
from safe_invariance_env.execution import Backend, run_jobs

SHORT_ENV = {"episode_seconds": 0.4}


def square_unless_three(number: int) -> int:
    if number == 3:
        raise ValueError("three is refused")
    return number * number


@pytest.mark.parametrize(
    ("name", "workers", "address", "error", "message"),
    [
        ("dask", 2, None, UnknownNameError, "backend: unknown backend 'dask'; valid: ('local'"),
        ("local", 0, None, ConfigError, "workers: expected an integer >= 1, got 0"),
        ("local", 2, "auto", ConfigError, "address: only the 'ray' backend joins a cluster"),
        ("ray", 2, "head node", ConfigError, "address: expected 'auto', HOST:PORT or ray://"),
        ("ray", 2, "ray://head:", ConfigError, "got 'ray://head:'"),
    ],
)
def test_bad_backends_are_refused_naming_the_field(name, workers, address, error, message):
    with pytest.raises(error) as caught:
        Backend(name, workers, address)
    assert message in str(caught.value)


@pytest.mark.parametrize("address", ["auto", "10.0.0.5:6379", "ray://head.lab:10001"])
def test_cluster_addresses_are_accepted(address: str) -> None:
    assert Backend("ray", 2, address).address == address


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failed_job_is_named_and_the_others_still_run(workers: int) -> None:
    jobs = [1, 2, 3, 4]
    with pytest.raises(JobsFailedError) as caught:
        run_jobs(square_unless_three, jobs, Backend("local", workers), lambda n: f"number {n}")
    error = caught.value
    assert error.results == [1, 4, None, 16]
    assert error.failures == [("number 3", "ValueError: three is refused")]
    assert "1 of 4 jobs failed (the other 3 ran to their end):\n  number 3: ValueError" in str(
        error
    )
    assert run_jobs(square_unless_three, [4, 1], Backend("local", workers)) == [16, 1]


def test_evaluation_failure_names_the_policy_seeds_and_settings_and_keeps_the_rest() -> None:
    with pytest.raises(JobsFailedError) as caught:
        evaluate(["zero", "no-such-policy"], SHORT_ENV, {}, 2, seed=7, settings=(False,), workers=1)
    [(job, _)] = caught.value.failures
    assert job.startswith("policy no-such-policy, shield off, seeds 7…8, env options")
    assert "'episode_seconds': 0.4" in job
    [zero, failed] = caught.value.results
    assert len(zero) == 2 and failed is None
    assert zero[0].safety["physics_steps"] == 400


def _fake_episode(seed: int) -> StudyEpisode:
    cut = seed % 4 == 1  # every 4th episode cut after 100 env steps by an infeasible step
    return StudyEpisode(
        seed, "fake", 2000 if cut else 10_000, 0, -1e-3, ("infeasible",) if cut else (), int(cut)
    )


def fake_study_job(job: StudyJob) -> list[StudyEpisode]:
    return [_fake_episode(seed) for seed in job.seeds]


@pytest.mark.parametrize("episodes_per_job", [1, 5, 50])
def test_the_study_runs_whole_rounds_to_the_target_whatever_the_job_size(
    monkeypatch, episodes_per_job: int
) -> None:
    monkeypatch.setattr(study_module, "run_study_job", fake_study_job)
    report = run_study(100_000, "sampled", Backend("local", 1), episodes_per_job, False)
    # 12 episodes (two rounds of 6) count 9×10000 + 3×2000 = 96000 < 1e5; 18 count 1.4e5
    assert report["episodes"] == 18
    assert report["physics_steps"] == 13 * 10_000 + 5 * 2000
    assert report["seeds"] == [0, 17]
    assert report["premise_breaks"] == {"infeasible": 5}
    assert report["episodes_cut_by_premise_break"] == report["infeasible_episodes"] == 5
    assert report["worst_h"] == -1e-3


def test_study_command_refuses_a_local_backend_with_an_address(capsys) -> None:
    assert study_main(["--address", "auto", "--physics-steps", "1"]) == 2
    assert "study: error: address: only the 'ray' backend" in capsys.readouterr().err


def test_the_ray_backend_without_ray_installed_says_how_to_get_it(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(ConfigError, match=r"Ray is not installed; expected it from pip install"):
        run_jobs(square_unless_three, [1], Backend("ray", 1))


def test_a_cluster_address_nothing_answers_at_is_refused_in_seconds() -> None:
    from safe_invariance_env.execution import _check_reachable

    with pytest.raises(ConfigError, match=r"address: no Ray cluster answers at '127.0.0.1:1'"):
        _check_reachable("127.0.0.1:1")
    with pytest.raises(ConfigError, match=r"at 'ray://127.0.0.1:1'"):
        _check_reachable("ray://127.0.0.1:1")
