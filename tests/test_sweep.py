"""Sweep files: their checks, and a tiny sweep run here (no Ray needed)."""

from __future__ import annotations

import csv

import pytest
import yaml

from agents.sweep import RECORD_KEYS, load_sweep
from agents.sweep.__main__ import main as sweep_main
from safe_invariance_env.errors import ConfigError

#: Every trial: one env, one rollout of 64 steps, 0.5 s episodes.
TINY = {
    "total_timesteps": 64,
    "n_envs": 1,
    "eval_episodes": 0,
    "checkpoint_every": 64,
    "ppo.n_steps": 64,
    "ppo.batch_size": 32,
    "ppo.n_epochs": 1,
    "env.episode_seconds": 0.5,
}


def write_sweep(tmp_path, **sweep):
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump({"name": "tiny", "set": TINY, **sweep}))
    return path


@pytest.mark.parametrize(
    ("sweep", "message"),
    [
        ({"parameters": {"seed": [0, 1]}}, "parameters: ['seed'] are set by the sweep itself"),
        ({"parameters": {"ppo.learning_rat": [1e-3]}}, "unknown option(s) ['learning_rat']"),
        ({"parameters": {"n_env": [1]}}, "parameters: unknown config key 'n_env'"),
        ({"parameters": {"n_envs": [0]}}, "n_envs: expected an integer >= 1, got 0"),
        ({"parameters": {"n_envs": []}}, "parameters.n_envs: expected a non-empty list"),
        ({"parameters": {"n_envs": [1]}, "seeds": [1, 1]}, "seeds: expected a non-empty list of"),
        ({"parameters": {"n_envs": [1]}, "searchh": "grid"}, "unknown sweep key(s) ['searchh']"),
        ({"seeds": [0]}, "expected a 'parameters' mapping"),
        ({"parameters": {"n_envs": [1]}, "search": "bayes"}, "search: expected one of ('grid'"),
        ({"parameters": {"n_envs": [1]}, "samples": 3}, "samples: only a random search"),
        (
            {"search": "random", "parameters": {"ppo.learning_rate": {"loguniform": [0, 1]}}},
            "parameters.ppo.learning_rate.loguniform: expected [LOW, HIGH] with 0 < LOW < HIGH",
        ),
        (
            {"search": "random", "parameters": {"ppo.learning_rate": {"normal": [0, 1]}}},
            "parameters.ppo.learning_rate: expected one of {uniform: [LOW, HIGH]}",
        ),
    ],
)
def test_bad_sweep_files_are_refused_naming_the_key(tmp_path, sweep, message) -> None:
    with pytest.raises(ConfigError) as caught:
        load_sweep(write_sweep(tmp_path, **sweep), runs_dir=str(tmp_path))
    assert message in str(caught.value)


def test_random_search_draws_within_the_bounds_and_repeats_with_its_seed(tmp_path) -> None:
    from agents.sweep.search import _local_variants

    path = write_sweep(
        tmp_path,
        search="random",
        samples=5,
        parameters={
            "ppo.learning_rate": {"loguniform": [1e-5, 1e-3]},
            "ppo.gamma": {"choice": [0.9, 0.99]},
        },
    )
    draws = _local_variants(load_sweep(path, runs_dir=str(tmp_path)))
    assert len(draws) == 5
    assert all(1e-5 <= d["ppo.learning_rate"] <= 1e-3 for d in draws)
    assert {d["ppo.gamma"] for d in draws} <= {0.9, 0.99}
    assert draws == _local_variants(load_sweep(path, runs_dir=str(tmp_path)))


def test_a_local_two_trial_sweep_writes_run_folders_table_and_plot(tmp_path, capsys) -> None:
    path = write_sweep(
        tmp_path, parameters={"ppo.learning_rate": [1e-4, 1e-3]}, seeds=[3], evaluation_episodes=1
    )
    assert sweep_main([str(path), "--runs-dir", str(tmp_path / "runs"), "--quiet"]) == 0
    folder = tmp_path / "runs" / "tiny"
    names = ["learning_rate-0.0001_seed-3", "learning_rate-0.001_seed-3"]
    for name in names:
        assert (folder / name / "model.zip").is_file()
        assert yaml.safe_load((folder / name / "config.yaml").read_text())["seed"] == 3
    with (folder / "trials.csv").open() as file:
        rows = list(csv.DictReader(file))
    assert list(rows[0]) == ["ppo.learning_rate", *RECORD_KEYS]
    assert [(row["trial"], float(row["ppo.learning_rate"])) for row in rows] == list(
        zip(names, [1e-4, 1e-3], strict=True)
    )
    assert all(row["violations_without_premise_break"] == "0" for row in rows)
    assert (folder / "trials.png").stat().st_size > 10_000
    out = capsys.readouterr().out
    assert "| learning_rate-0.0001_seed-3 |" in out
    assert f"wrote {folder / 'trials.csv'}" in out
