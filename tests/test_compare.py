"""``python -m agents.compare`` on a tiny budget: every row of the comparison, its JSON
schema, that runs are reused (not retrained) on a second call, and the refusals."""

from __future__ import annotations

import json

import pytest

from agents import compare

TINY = [
    "total_timesteps=64",
    "n_envs=1",
    "checkpoint_every=64",
    "ppo.n_steps=64",
    "ppo.batch_size=32",
    "ppo.n_epochs=1",
    "env.episode_seconds=0.5",
]
KEYS = {"name", "algorithm", "shielded_training", "shielded_eval", "action", "seeds",
        "success_mean", "success_ci95", "return_mean", "eval_cost_mean",
        "train_violation_steps_mean", "train_cost_mean", "env_steps_mean",
        "wall_seconds_mean", "per_seed"}  # fmt: skip


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    folder = tmp_path_factory.mktemp("compare")
    argv = ["--quiet", "--seeds", "2", "--other-seeds", "1", "--episodes", "2",
            "--torque-timesteps", "64", "--runs-dir", str(folder / "runs"),
            "--json", str(folder / "rl.json"), "--markdown", str(folder / "rl.md"),
            "--plot", str(folder / "curves.png"), "--set", *TINY]  # fmt: skip
    assert compare.main(argv) == 0
    return folder, argv, json.loads((folder / "rl.json").read_text())


def test_every_row_is_written_with_its_seeds_and_columns(compared) -> None:
    folder, _, document = compared
    rows = {row["name"]: row for row in document["rows"]}
    assert list(rows) == list(compare.ROW_NAMES)
    for name, row in rows.items():
        expected = set(KEYS)
        if name == "impedance_shielded":  # nothing trained
            expected -= {"env_steps_mean", "wall_seconds_mean"}
        if name in ("impedance_shielded", "ppo_unshielded_deployed_shielded"):
            expected -= {"train_violation_steps_mean", "train_cost_mean"}  # the source's
        assert set(row) >= expected, (name, expected - set(row))
        assert 0.0 <= row["success_mean"] <= 1.0
    assert [rows[n]["seeds"] for n in compare.ROW_NAMES] == [2, 2, 2, 2, 1, 0]
    assert rows["ppo_shielded"]["shielded_training"] is True
    assert rows["ppo_lagrangian"]["algorithm"] == "ppo_lagrangian"
    assert rows["ppo_torque_shielded"]["action"] == "torque"
    # the deployed row evaluates the unshielded row's own runs, shielded
    deployed = [e["run"] for e in rows["ppo_unshielded_deployed_shielded"]["per_seed"]]
    assert deployed == [e["run"] for e in rows["ppo_unshielded"]["per_seed"]]
    assert rows["ppo_unshielded_deployed_shielded"]["shielded_eval"] is True
    # behind the shield nothing violates without an earlier premise break
    for name in ("ppo_shielded", "ppo_unshielded_deployed_shielded", "impedance_shielded"):
        assert rows[name]["eval_violations_without_premise_break_mean"] == 0
    assert rows["ppo_shielded"]["train_violation_steps_without_premise_break_mean"] == 0
    runs = folder / "runs" / "rl_comparison"
    lagrangian = json.loads((runs / "ppo_lagrangian_seed0" / "summary.json").read_text())
    assert lagrangian["algorithm"] == "ppo_lagrangian" and lagrangian["shielded"] is False
    assert document["eval_seeds"] == [compare.EVAL_SEED, compare.EVAL_SEED + 1]
    assert (folder / "curves.png").stat().st_size > 10_000
    assert "| `ppo_shielded` | shielded | shielded | 2 |" in (folder / "rl.md").read_text()


def test_a_second_call_reuses_the_finished_runs(compared, capsys) -> None:
    folder, argv, document = compared
    model = folder / "runs" / "rl_comparison" / "ppo_shielded_seed0" / "model.zip"
    before = model.stat().st_mtime_ns
    assert compare.main(argv) == 0
    assert model.stat().st_mtime_ns == before
    again = json.loads((folder / "rl.json").read_text())
    assert [r["success_mean"] for r in again["rows"]] == [
        r["success_mean"] for r in document["rows"]
    ]


def test_the_deployed_row_needs_its_source_and_bad_overrides_fail_first(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        compare.parse_args(["--rows", "ppo_unshielded_deployed_shielded"])
    assert exit_info.value.code == 2
    assert "evaluates the runs of ['ppo_unshielded']; add it" in capsys.readouterr().err
    argv = ["--quiet", "--runs-dir", str(tmp_path), "--set", "ppo.batch_size=0"]
    assert compare.main(argv) == 2
    assert "ppo.batch_size: expected an integer >= 2, got 0" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_a_run_of_another_config_is_refused_not_reused(compared, capsys) -> None:
    _, argv, _ = compared
    assert compare.main([*argv, "ppo.learning_rate=0.001"]) == 2
    err = capsys.readouterr().err
    assert (
        "ppo_shielded_seed0: trained with another config (ppo.learning_rate: 0.0003 → 0.001)" in err
    )
    stored = {"seed": 0, "ppo": {"n_steps": 64}, "total_timesteps": 64, "runs_dir": "a"}
    wanted = {"seed": 0, "ppo": {"n_steps": 32}, "total_timesteps": 128, "runs_dir": "b"}
    assert compare.config_changes(stored, wanted) == ["ppo.n_steps: 64 → 32"]


def test_a_killed_run_is_resumed_from_its_checkpoint(compared, capsys) -> None:
    folder, argv, _ = compared
    run = folder / "runs" / "rl_comparison" / "ppo_shielded_seed1"
    (run / "summary.json").unlink()  # killed: config and checkpoints, no model.zip
    (run / "model.zip").unlink()
    assert list(run.glob("checkpoints/*.zip"))
    assert compare.main(argv) == 0
    summary = json.loads((run / "summary.json").read_text())
    assert summary["interrupted"] is False and summary["total_timesteps"] == 64
    stray = folder / "runs" / "rl_comparison" / "ppo_lagrangian_seed1"
    (stray / "config.yaml").unlink()
    assert compare.main(argv) == 2
    assert (
        "ppo_lagrangian_seed1: exists but is not a train.py run folder" in capsys.readouterr().err
    )
