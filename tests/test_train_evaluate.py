"""train.py and evaluate.py end to end on tiny budgets, their outputs and their errors."""

from __future__ import annotations

import hashlib
import json
import pickle
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

import agents.evaluate as evaluate
import agents.train as train
from agents import training
from safe_invariance_env import evaluation
from safe_invariance_env.core.validation import InvalidInputError
from safe_invariance_env.evaluation import curves
from safe_invariance_env.paper import experiment as paper

ROOT = Path(__file__).resolve().parents[1]
SHORT_ENV = {"episode_seconds": 0.4}
#: A tiny run: one env, rollouts of 64 steps, a checkpoint every 64 steps.
TINY_RUN = [
    "n_envs=1",
    "eval_episodes=0",
    "checkpoint_every=64",
    "ppo.n_steps=64",
    "ppo.batch_size=32",
    "ppo.n_epochs=1",
    "env.episode_seconds=0.5",
]


def test_configs_train_yaml_is_the_default_config() -> None:
    assert yaml.safe_load((ROOT / "configs" / "train.yaml").read_text()) == train.DEFAULTS


def test_tiny_ppo_run_behind_the_shield_saves_model_config_and_summary(tmp_path, capsys) -> None:
    code = train.main(
        [
            "--quiet",
            "--name",
            "tiny",
            "--set",
            "total_timesteps=128",
            "n_envs=1",
            "eval_episodes=0",
            "checkpoint_every=64",
            f"runs_dir={tmp_path}",
            "ppo.n_steps=64",
            "ppo.batch_size=32",
            "ppo.n_epochs=2",
            "env.episode_seconds=0.5",
        ]
    )
    out = capsys.readouterr().out
    assert code == 0
    run = tmp_path / "tiny"
    assert f"saved model: {run / 'model.zip'}" in out
    assert "PPO 128 steps (shielded)" in out
    assert (run / "model.zip").is_file()
    assert sorted(p.name for p in (run / "checkpoints").iterdir())  # checkpoints written
    assert any((run / "tb").rglob("events.out.tfevents.*"))
    config = yaml.safe_load((run / "config.yaml").read_text())
    assert config["total_timesteps"] == 128
    assert config["env"] == {
        "action": "ee_velocity",
        "weight_progress": 3.0,
        "weight_precision": 1.0,
        "episode_seconds": 0.5,
    }
    assert config["shield"]["enabled"] is True
    summary = json.loads((run / "summary.json").read_text())
    safety = summary["training_safety"]
    assert safety["physics_steps"] == 128 * 20
    assert safety["violations"] == 0
    assert safety["limit_violations"] == 0
    # the trained model loads back as a policy for the same env
    from safe_invariance_env.controllers import make_controller
    from safe_invariance_env.envs.factory import make_env

    policy = make_controller(str(run), make_env(config["env"], None))
    assert policy(np.zeros(29)).shape == (3,)
    assert summary["interrupted"] is False
    # a finished run is not resumed unless given a larger total
    assert train.main(["--resume", str(run)]) == 2
    err = capsys.readouterr().err.strip()
    assert "finished at 128 steps of total_timesteps 128" in err
    assert "expected --total-timesteps > 128" in err
    assert "\n" not in err


@pytest.fixture(scope="module")
def compared_run(tmp_path_factory) -> tuple[Path, dict]:
    """A tiny shielded run with its unshielded twin and a 1-episode evaluation:
    (run folder, summary)."""
    runs = tmp_path_factory.mktemp("runs")
    tiny = [item for item in TINY_RUN if not item.startswith("eval_episodes")]
    argv = ["--quiet", "--name", "tiny", "--compare-unshielded", "--set", f"runs_dir={runs}"]
    assert train.main([*argv, "total_timesteps=128", "eval_episodes=1", *tiny]) == 0
    run = runs / "tiny"
    return run, json.loads((run / "summary.json").read_text())


def test_summary_has_the_evaluation_and_the_unshielded_twin(compared_run, capsys) -> None:
    run, summary = compared_run
    twin = summary["unshielded"]
    # the shield timed every physics step of the 128 env steps of 20 ms (1 ms each)
    latency = summary["shield_latency"]
    assert latency["samples"] == 128 * 20
    assert 0.0 < latency["p50_us"] <= latency["p99_us"] <= latency["max_us"]
    assert "shield_latency" not in json.loads((run / "unshielded" / "summary.json").read_text())
    assert twin["run"] == str(run / "unshielded")
    assert json.loads((run / "unshielded" / "summary.json").read_text())["shielded"] is False
    for result in (summary, twin):
        assert result["total_timesteps"] == 128
        assert result["eval_episodes"] == 1
        assert 0.0 <= result["eval_success_rate"] <= 1.0
        assert isinstance(result["eval_violations"], int)
        assert isinstance(result["eval_violations_without_premise_break"], int)
        assert 0.0 <= result["eval_shield_active"] <= 1.0
        assert isinstance(result["training_safety"]["episodes_violated_without_premise_break"], int)
        for window in ("training_first_10pct", "training_last_10pct"):
            assert set(result[window]) == set(curves.CURVES)
        initial = result["eval_initial"]  # the untrained policy on the same seeds
        assert set(initial) == {
            "success_rate",
            "return",
            "violations",
            "violations_without_premise_break",
            "episodes_violated_without_premise_break",
            "shield_active",
        }
        assert 0.0 <= initial["shield_active"] <= 1.0
    assert summary["eval_violations_without_premise_break"] == 0
    assert twin["eval_shield_active"] == 0.0  # evaluated in its own (unshielded) setting
    deployed = twin["eval_deployed_shielded"]
    assert deployed["violations_without_premise_break"] == 0
    assert 0.0 <= deployed["shield_active"] <= 1.0
    assert "eval_deployed_shielded" not in summary
    assert summary["eval_initial"]["violations_without_premise_break"] == 0
    assert (run / "curves.png").stat().st_size > 20_000
    assert (run / "unshielded" / "curves.png").is_file()


def test_vecnormalize_statistics_are_saved_and_used_by_evaluation(compared_run) -> None:
    from stable_baselines3.common.vec_env import VecNormalize

    from safe_invariance_env.controllers import make_controller
    from safe_invariance_env.controllers.sb3 import normalization_path
    from safe_invariance_env.envs.factory import make_env

    run, _ = compared_run
    for checkpoint in (run / "checkpoints").glob("ppo_*_steps.zip"):
        assert normalization_path(checkpoint).is_file(), checkpoint
    env = make_env(yaml.safe_load((run / "config.yaml").read_text())["env"], None)
    policy = make_controller(str(run), env)
    with (run / "vecnormalize.pkl").open("rb") as file:
        statistics = pickle.load(file)
    assert isinstance(statistics, VecNormalize)
    assert statistics.obs_rms.count > 64  # updated in training
    obs, _ = env.reset(seed=3)
    expected = np.clip(
        (obs - statistics.obs_rms.mean) / np.sqrt(statistics.obs_rms.var + statistics.epsilon),
        -statistics.clip_obs,
        statistics.clip_obs,
    )
    np.testing.assert_allclose(policy.normalize(obs), expected, rtol=1e-5, atol=1e-5)
    assert not np.allclose(policy.normalize(obs), obs)
    action, _ = policy.model.predict(expected.astype(np.float32), deterministic=True)
    np.testing.assert_allclose(policy(obs), np.clip(action, -1, 1), atol=1e-6)
    env.close()
    # initial/: the policy and statistics before the first env step, which the summary's
    # eval_initial evaluates
    with (run / "initial" / "vecnormalize.pkl").open("rb") as file:
        assert pickle.load(file).obs_rms.count < 1
    untrained = make_controller(str(run / "initial" / "model.zip"), env).model.policy
    trained = policy.model.policy
    assert any(
        not np.array_equal(before.detach().numpy(), after.detach().numpy())
        for before, after in zip(untrained.parameters(), trained.parameters(), strict=True)
    )


def test_episode_means_average_the_curves_over_finished_episodes() -> None:
    def record(active: float, violations: int, broke: bool, success: bool) -> dict:
        safety = {
            "shield_active": active,
            "violations": violations,
            "limit_violations": 1,
            "violations_before_premise_break": 0 if broke else violations,
            "first_premise_break_step": 3 if broke else -1,
        }
        return {"step": 1, "return": -2.0, "success": success, "safety": safety}

    means = curves.episode_means(
        [record(0.2, 4, True, True), record(0.6, 0, False, False), {"step": 2, "return": 1.0}]
    )
    assert means == {
        "return": -2.0,
        "success_rate": 0.5,
        "shield_active": pytest.approx(0.4),
        "violations": 3.0,
        "violations_without_premise_break": 0.0,
        "premise_breaks": 0.5,
    }
    assert curves.episode_means([]) == {}


def test_trailing_means_start_at_the_first_episode() -> None:
    # A fall inside the first window shows: the first points average fewer episodes.
    values = [0.8, 0.4, 0.0, 0.0, 0.0, 0.0]
    assert curves.trailing_means(values, 3) == pytest.approx([0.8, 0.6, 0.4, 4 / 30, 0.0, 0.0])
    assert curves.trailing_means(values, 1) == pytest.approx(values)
    assert curves.trailing_means(values, 100) == pytest.approx(np.cumsum(values) / np.arange(1, 7))
    assert len(curves.trailing_means([], 3)) == 0
    with pytest.raises(InvalidInputError, match="window: expected an integer >= 1, got 0"):
        curves.trailing_means(values, 0)


def test_learning_curves_mark_the_untrained_and_trained_evaluation(tmp_path) -> None:
    from agents.training import evaluation_points
    from safe_invariance_env.evaluation.plots import plot_learning_curves

    summary = {
        "eval_success_rate": 0.7,
        "eval_shield_active": 0.06,
        "eval_initial": {"success_rate": 0.0, "shield_active": 0.36, "return": -500.0},
    }
    points = evaluation_points(summary)
    assert points == {
        "untrained": {"success_rate": 0.0, "shield_active": 0.36},
        "trained": {"success_rate": 0.7, "shield_active": 0.06},
    }
    assert evaluation_points({}) == {}
    safety = {
        "shield_active": 0.1,
        "violations": 0,
        "limit_violations": 0,
        "violations_before_premise_break": 0,
        "first_premise_break_step": -1,
    }
    records = [{"step": 1000 * k, "return": -1.0, "safety": safety} for k in range(1, 50)]
    path = tmp_path / "curves.png"
    plot_learning_curves({"shielded": records}, path, {"shielded": points})
    assert path.stat().st_size > 20_000


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--config", "missing.yaml"], "config file not found: missing.yaml"),
        (["--set", "ppo.learning_rat=1e-4"], "ppo: unknown option(s) ['learning_rat']"),
        (["--set", "shiled.enabled=false"], "unknown config key 'shiled'"),
        (["--set", "env.frame_skp=5"], "unknown option(s) ['frame_skp']"),
        (["--set", "total_timesteps=-5"], "total_timesteps: expected an integer >= 1, got -5"),
        (["--set", "n_envs"], "expected KEY=VALUE"),
        (["--set", "shield.solver=simplex"], "shield: unknown solver 'simplex'"),
        (["--set", "shield.gamma={sphre: -5}"], "gamma: unknown constraint kind(s) ['sphre']"),
        (
            ["--set", "shield.gama=-5"],
            "shield: unknown setting(s) ['gama'] (did you mean 'gamma'?)",
        ),
        (["--set", "shield.margin=-0.1"], "margin: expected a distance >= 0 m"),
        (
            ["--set", "ppo.learning_rate=abc"],
            "ppo.learning_rate: expected a finite number > 0, got 'abc'",
        ),
        (["--set", "seed=abc"], "seed: expected an integer >= 0, got 'abc'"),
        (
            ["--set", "ppo.policy_kwargs.net_arch=[64,abc]"],
            "ppo.policy_kwargs.net_arch[1]: expected an integer >= 1, got 'abc'",
        ),
        (["--set", "ppo.batch_size=0"], "ppo.batch_size: expected an integer >= 2, got 0"),
        (["--set", "shield.enabled=maybe"], "shield.enabled: expected true or false, got 'maybe'"),
        (["--set", "shield.enabled=yes"], "shield.enabled: expected true or false, got 'yes'"),
        (["--set", "eval_episodes=-1"], "eval_episodes: expected an integer >= 0, got -1"),
        (["--set", "n_envs=0"], "n_envs: expected an integer >= 1, got 0"),
        (["--set", "ppo.gamma=1.5"], "ppo.gamma: expected a finite number in [0, 1], got 1.5"),
        (["--set", "ppo.n_epochs=2.5"], "ppo.n_epochs: expected an integer >= 1, got 2.5"),
        (["--set", "ppo.seed=3"], "ppo: ['seed'] cannot be set here"),
        (["--set", "intervention_penalty=.inf"], "intervention_penalty: expected a finite number"),
        (
            ["--set", "train_episode_seconds=0"],
            "train_episode_seconds: expected a finite number > 0 or null, got 0",
        ),
        (["--set", "env.action=ee_speed"], "action: expected one of ('torque', 'joint_velocity'"),
        (["--set", "env.ee_speed=-1"], "ee_speed: expected a finite number > 0 m/s, got -1"),
    ],
)
def test_train_bad_inputs_give_one_clear_line(argv, message, capsys, tmp_path) -> None:
    assert train.main([*argv, "--set", f"runs_dir={tmp_path}"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("train.py: error: ")
    assert message in err
    assert "\n" not in err
    assert not list(tmp_path.iterdir())  # nothing was started


def test_train_episode_seconds_shortens_the_training_episodes_only(tmp_path) -> None:
    argv = ["--quiet", "--name", "short", "--set", f"runs_dir={tmp_path}", *TINY_RUN]
    assert train.main([*argv, "total_timesteps=64", "train_episode_seconds=0.1"]) == 0
    records = training.read_records(tmp_path / "short")
    assert len(records) == 64 // 5  # 0.1 s at 50 Hz: 5 env steps per training episode
    assert {r["safety"]["env_steps"] for r in records} == {5}
    config = yaml.safe_load((tmp_path / "short" / "config.yaml").read_text())
    assert config["env"]["episode_seconds"] == 0.5  # what evaluation runs
    assert training.training_env_options(config)["episode_seconds"] == 0.1


def test_ppo_learning_rate_in_exponent_notation_is_a_number(tmp_path) -> None:
    config = train.resolve_config(None, ["ppo.learning_rate=1e-4", f"runs_dir={tmp_path}"])
    assert config["ppo"]["learning_rate"] == pytest.approx(1e-4)


def test_a_run_that_fails_to_start_leaves_no_folder(tmp_path, capsys, monkeypatch) -> None:
    def fail(*_args):
        raise InvalidInputError("env processes: could not start")

    monkeypatch.setattr(training, "_setup", fail)
    assert train.main(["--quiet", "--set", f"runs_dir={tmp_path}", *TINY_RUN]) == 2
    assert "could not start" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


@pytest.fixture(scope="module")
def interrupted_run(tmp_path_factory) -> tuple[Path, str]:
    """``python train.py`` on a tiny config, sent SIGINT after its first checkpoint:
    (run folder, stderr)."""
    runs = tmp_path_factory.mktemp("runs")
    run = runs / "tiny"
    argv = ["--quiet", "--name", "tiny", "--set", "total_timesteps=100000", f"runs_dir={runs}"]
    process = subprocess.Popen(
        [sys.executable, str(ROOT / "train.py"), *argv, *TINY_RUN],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # A test run started in the background (`pytest &`) ignores SIGINT, and train.py
        # keeps a signal it was started to ignore ignored: give it the default back.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 180
    while not list(run.glob("checkpoints/*.zip")):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "no checkpoint within 180 s"
        time.sleep(0.2)
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=120)
    assert process.returncode == 128 + signal.SIGINT, err
    assert out == ""
    return run, err


def test_sigint_saves_model_and_summary_and_prints_the_resume_command(interrupted_run) -> None:
    from stable_baselines3 import PPO

    run, err = interrupted_run
    line = err.strip()
    assert "\n" not in line  # one line, no traceback
    assert line.startswith("train.py: interrupted (SIGINT) at ")
    assert str(run) in line
    assert line.endswith(f"resume with: {train.python_command()} train.py --resume {run}")
    # an interpreter under the current folder (README's .venv) is named relative to it
    inside = Path(sys.executable).is_relative_to(Path.cwd())
    assert Path(train.python_command()).is_absolute() != inside
    summary = json.loads((run / "summary.json").read_text())
    assert summary["interrupted"] is True
    steps = summary["total_timesteps"]
    assert steps > 0 and steps % 64 == 0  # whole rollouts learned from
    assert PPO.load(run / "model.zip", device="cpu").num_timesteps == steps
    assert summary["training_safety"]["violations"] == 0
    assert yaml.safe_load((run / "config.yaml").read_text())["total_timesteps"] == 100_000
    records = [json.loads(line) for line in (run / "episodes.jsonl").read_text().splitlines()]
    assert records and all(r["step"] <= steps for r in records)
    assert summary["training_safety"]["episodes"] == sum("safety" in r for r in records)


def test_resume_continues_the_step_count_to_the_total(interrupted_run, tmp_path, capsys):
    from stable_baselines3 import PPO

    run = tmp_path / "tiny"
    shutil.copytree(interrupted_run[0], run)
    original_logs = {p: p.stat().st_size for p in (interrupted_run[0] / "tb").rglob("*")}
    copied_logs = sum(p.stat().st_size for p in (run / "tb").rglob("*"))
    done = json.loads((run / "summary.json").read_text())["total_timesteps"]
    total = done + 128
    code = train.main(["--quiet", "--resume", str(run), "--total-timesteps", str(total)])
    assert code == 0, capsys.readouterr().err
    assert f"saved model: {run / 'model.zip'}" in capsys.readouterr().out
    summary = json.loads((run / "summary.json").read_text())
    assert summary["interrupted"] is False
    assert summary["total_timesteps"] == total
    assert PPO.load(run / "model.zip", device="cpu").num_timesteps == total
    assert yaml.safe_load((run / "config.yaml").read_text())["total_timesteps"] == total
    steps = [json.loads(line)["step"] for line in (run / "episodes.jsonl").read_text().splitlines()]
    assert steps == sorted(steps) and steps[-1] <= total and steps[0] <= done
    assert [p.name for p in (run / "tb").iterdir()] == ["ppo_1"]  # one continued curve
    assert sum(p.stat().st_size for p in (run / "tb").rglob("*")) > copied_logs
    assert {p: p.stat().st_size for p in (interrupted_run[0] / "tb").rglob("*")} == original_logs


def _checksums(run: Path) -> dict[str, str]:
    return {
        str(path.relative_to(run)): hashlib.sha256(path.read_bytes()).hexdigest()
        for path in sorted(run.rglob("*"))
        if path.is_file()
    }


def _garbage(path: Path) -> None:
    path.write_bytes(bytes(range(256)) * 4)


def _add_unknown_key(run: Path) -> None:
    config = run / "config.yaml"
    config.write_text(config.read_text() + "learning_rat: 1\n")


_NOT_A_ZIP = "model.zip is damaged (BadZipFile"
_DAMAGES = {
    "empty model.zip": (lambda run: (run / "model.zip").write_bytes(b""), _NOT_A_ZIP),
    "garbage model.zip": (lambda run: _garbage(run / "model.zip"), _NOT_A_ZIP),
    "garbage vecnormalize.pkl": (
        lambda run: _garbage(run / "vecnormalize.pkl"),
        "vecnormalize.pkl does not unpickle",
    ),
    "no vecnormalize.pkl": (
        lambda run: (run / "vecnormalize.pkl").unlink(),
        "its VecNormalize statistics vecnormalize.pkl are missing",
    ),
    "unknown config key": (_add_unknown_key, "config.yaml: unknown config key 'learning_rat'"),
    "garbage episodes.jsonl": (
        lambda run: (run / "episodes.jsonl").write_text('{"step": 1}\nnot json\n{"step": 2}\n'),
        "episodes.jsonl: line 2 is not a JSON record",
    ),
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(_DAMAGES))
def test_resume_of_a_damaged_run_is_one_line_and_changes_no_byte(
    interrupted_run, tmp_path, capsys, name: str
) -> None:
    """With no intact checkpoint to fall back on, each damage ends in one line naming the
    file and the cause, and every file of the run folder is byte for byte as before."""
    run = tmp_path / "tiny"
    shutil.copytree(interrupted_run[0], run)
    shutil.rmtree(run / "checkpoints")
    damage, message = _DAMAGES[name]
    damage(run)
    before = _checksums(run)
    done = json.loads((run / "summary.json").read_text())["total_timesteps"]
    code = train.main(["--quiet", "--resume", str(run), "--total-timesteps", str(done + 128)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert "\n" not in err and message in err, err
    assert _checksums(run) == before


def test_resume_falls_back_to_the_newest_intact_checkpoint_in_one_line(
    interrupted_run, tmp_path, capsys
) -> None:
    run = tmp_path / "tiny"
    shutil.copytree(interrupted_run[0], run)
    _garbage(run / "model.zip")
    newest = training.saved_models(run)[1]  # the newest checkpoint, behind model.zip
    assert newest.path.parent.name == "checkpoints"
    start = training.learned_steps(newest.steps, 64)
    code = train.main(["--resume", str(run), "--total-timesteps", str(start + 100)])
    out, err = capsys.readouterr()
    assert code == 0, err
    said = [line for line in err.splitlines() if "resuming from" in line]
    assert said == [
        f"train.py: model.zip is damaged (BadZipFile: File is not a zip file); resuming from "
        f"checkpoints/{newest.path.name} ({newest.steps} steps) instead"
    ]
    # 100 steps past a whole rollout are not a whole rollout: the rounding is said
    assert f"total_timesteps {start + 100} is not a whole number of rollouts" in out
    summary = json.loads((run / "summary.json").read_text())
    assert summary["total_timesteps"] == start + 128 and summary["interrupted"] is False
    assert training.damage(training.latest_model(run), vec_normalize=True) is None


def test_resume_refuses_options_that_belong_to_the_run_config(capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        train.parse_args(["--resume", "runs/x", "--set", "seed=1"])
    assert exit_info.value.code == 2
    assert "--resume takes the run's own config; drop --set" in capsys.readouterr().err


def test_no_shield_names_its_run_unless_the_user_does(tmp_path) -> None:
    # --no-shield's run name is a default: a config file or --set name=... wins over it.
    no_shield = {"name": "ppo_unshielded"}
    assert train.resolve_config(None, [], no_shield)["name"] == "ppo_unshielded"
    assert train.resolve_config(None, ["name=mine"], no_shield)["name"] == "mine"
    assert train.resolve_config(None, ["name=mine"], no_shield, name="flag")["name"] == "flag"
    config_file = tmp_path / "config.yaml"
    config_file.write_text("name: from_file\n")
    assert train.resolve_config(config_file, [], no_shield)["name"] == "from_file"
    assert train.resolve_config(None, [])["name"] == "ppo_shielded"


def test_compare_unshielded_needs_a_shielded_run(capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        train.parse_args(["--no-shield", "--compare-unshielded"])
    assert exit_info.value.code == 2
    assert "--compare-unshielded trains the unshielded twin" in capsys.readouterr().err


def test_latest_model_of_a_killed_run_is_its_newest_checkpoint(tmp_path) -> None:
    (tmp_path / "config.yaml").write_text("{}")
    (tmp_path / "checkpoints").mkdir()
    for steps in (64, 192, 128):
        (tmp_path / "checkpoints" / f"ppo_{steps}_steps.zip").write_bytes(b"")
    saved = training.latest_model(tmp_path)
    assert (saved.path.name, saved.steps, saved.finished) == ("ppo_192_steps.zip", 192, False)
    assert training.learned_steps(192, 64) == 128  # taken in rollout 3, before its update
    assert training.learned_steps(193, 64) == 192


def test_a_run_stopped_at_a_checkpoint_step_evaluates_and_resumes_from_model_zip(tmp_path):
    # Stopped at step 128 of 64-step rollouts: SB3 wrote ppo_128_steps.zip at that step
    # (weights of rollout 1) and model.zip was saved at the 64 steps learned from.
    (tmp_path / "config.yaml").write_text("n_envs: 1\nppo: {n_steps: 64}\n")
    (tmp_path / "summary.json").write_text('{"total_timesteps": 64, "interrupted": true}')
    (tmp_path / "model.zip").write_bytes(b"")
    (tmp_path / "checkpoints").mkdir()
    for steps in (64, 128):
        (tmp_path / "checkpoints" / f"ppo_{steps}_steps.zip").write_bytes(b"")
    saved = training.saved_models(tmp_path)
    assert [(m.path.name, m.steps) for m in saved] == [
        ("model.zip", 64),
        ("ppo_128_steps.zip", 128),
        ("ppo_64_steps.zip", 64),
    ]
    assert saved[0].interrupted and not saved[0].finished
    # one rollout further, the checkpoint has learned more than model.zip
    (tmp_path / "checkpoints" / "ppo_192_steps.zip").write_bytes(b"")
    assert training.latest_model(tmp_path).path.name == "ppo_192_steps.zip"


def test_evaluate_run_of_an_interrupted_or_checkpoint_only_run(interrupted_run, tmp_path, capsys):
    run = tmp_path / "tiny"
    shutil.copytree(interrupted_run[0], run)
    steps = json.loads((run / "summary.json").read_text())["total_timesteps"]
    argv = ["--run", str(run), "--policy", "zero", "--episodes", "1", "--workers", "1"]
    assert evaluate.main([*argv, "--only", "shielded"]) == 0
    out = capsys.readouterr().out
    assert f"{run} was interrupted; evaluating {run / 'model.zip'} ({steps} steps)" in out
    assert "| ppo " in out
    (run / "model.zip").unlink()
    (run / "summary.json").unlink()
    newest = max(run.glob("checkpoints/*.zip"), key=lambda p: int(p.stem.split("_")[1]))
    assert evaluate.main([*argv, "--only", "shielded"]) == 0
    line = f"{run} did not finish (no model.zip); evaluating {newest}"
    assert line in capsys.readouterr().out


def test_evaluate_names_two_models_apart(interrupted_run, tmp_path, capsys) -> None:
    # Two models are two rows per setting and two plots, not one "ppo" written twice.
    from agents.evaluate import policy_labels

    run = tmp_path / "tiny"
    shutil.copytree(interrupted_run[0], run)
    checkpoint = min(run.glob("checkpoints/*.zip"), key=lambda p: int(p.stem.split("_")[1]))
    argv = ["--run", str(run), "--policy", str(checkpoint), "zero", "--episodes", "1"]
    out, plots = tmp_path / "result.json", tmp_path / "plots"
    options = ["--workers", "1", "--only", "shielded", "--json", str(out), "--plots", str(plots)]
    assert evaluate.main([*argv, *options]) == 0
    payload = json.loads(out.read_text())
    labels = [row["policy"] for row in payload["results"]]
    assert labels == [f"ppo:tiny/{checkpoint.stem}", "zero", "ppo:tiny"]
    latency = payload["run_dependent"]["shield_latency"]  # one per shielded policy
    assert list(latency) == [f"{label} shield on" for label in labels]
    assert all(entry["samples"] > 0 for entry in latency.values())
    assert (plots / f"episode_ppo_tiny_{checkpoint.stem}.png").is_file()
    assert (plots / "episode_ppo_tiny.png").is_file()
    assert policy_labels(["a/model.zip", "zero"]) == {"a/model.zip": "ppo", "zero": "zero"}
    assert policy_labels(["a/model.zip", "b/a/model.zip"]) == {
        "a/model.zip": "ppo:a/model.zip",
        "b/a/model.zip": "ppo:b/a/model.zip",
    }


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--seed", "-5"], "argument --seed: expected an integer >= 0, got '-5'"),
        (["--episodes", "0"], "argument --episodes: expected an integer >= 1, got '0'"),
        (["--workers", "0"], "argument --workers: expected an integer >= 1, got '0'"),
        (["--episodes", "two"], "argument --episodes: expected an integer >= 1, got 'two'"),
    ],
)
def test_evaluate_refuses_bad_numbers_while_parsing(argv, message, capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        evaluate.parse_args(argv)
    assert exit_info.value.code == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == f"evaluate.py: error: {message}"


def test_default_table_of_the_default_policies_fits_100_columns() -> None:
    worst = {  # the widest values seen in the README's table, and wider
        "violations": 13625,
        "limit_violations": 1_136_150,
        "violations_without_premise_break": 1_136_150,
        "min_clearance": -0.39,
        "success_rate": 1.0,
        "mean_return": -12345.6,
    }
    rows = [
        {**worst, "policy": policy, "shielded": shielded}
        for policy in ("impedance", "random", "adversarial", "ppo")
        for shielded in (True, False)
    ]
    lines = evaluation.markdown_table(rows, evaluation.COMPACT_COLUMNS).splitlines()
    assert max(map(len, lines)) <= 100
    assert [c.strip() for c in lines[0].strip("|").split("|")] == [
        "policy",
        "shield",
        "violations",
        "viol. w/o break",
        "min clear. m",
        "success",
        "return",
    ]
    assert "| 1149775 " in lines[2]  # human + limit violations


def test_evaluate_help_explains_every_column(capsys) -> None:
    with pytest.raises(SystemExit):
        evaluate.parse_args(["--help"])
    help_text = capsys.readouterr().out
    for column in evaluation.COLUMNS:
        assert f"  {column.title}  " in help_text
    assert "the guarantee says 0" in help_text


def test_evaluate_two_short_episodes_writes_json_with_the_documented_keys(tmp_path, capsys):
    env_config = tmp_path / "env.yaml"
    env_config.write_text(yaml.safe_dump(SHORT_ENV))
    out_json = tmp_path / "results.json"
    code = evaluate.main(
        [
            "--policy",
            "zero",
            "adversarial",
            "--episodes",
            "2",
            "--workers",
            "2",
            "--env-config",
            str(env_config),
            "--json",
            str(out_json),
            "--markdown",
            str(tmp_path / "table.md"),
            "--plots",
            str(tmp_path / "plots"),
            "--iso-15066",
            "0.1",
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "| policy" in printed and "min S − S_p (m)" in printed
    results = json.loads(out_json.read_text())["results"]
    assert [(r["policy"], r["shielded"]) for r in results] == [
        ("zero", True),
        ("zero", False),
        ("adversarial", True),
        ("adversarial", False),
    ]
    for row in results:
        assert tuple(row) == (*evaluation.RESULT_KEYS, "iso_15066")
        assert row["iso_15066"]["probes"] == 2 * 4  # 0.4 s episodes, a probe every 0.1 s
        assert row["episodes"] == 2
        assert row["physics_steps"] == 2 * 400
        if row["shielded"]:
            assert row["episodes_violated_without_premise_break"] == 0
            assert row["violations_without_premise_break"] == 0
    shielded = {r["policy"]: r for r in results if r["shielded"]}
    assert shielded["adversarial"]["violations"] == 0
    assert shielded["adversarial"]["limit_violations"] == 0
    assert (tmp_path / "table.md").read_text().startswith("| policy")
    for name in ("episode_zero.png", "episode_adversarial.png", "clearance_histograms.png"):
        assert (tmp_path / "plots" / name).stat().st_size > 10_000


def test_evaluate_writes_a_gif_and_an_mp4_and_no_plots_unasked(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # where figures/evaluation/ was written by default
    env_config = tmp_path / "env.yaml"
    env_config.write_text(yaml.safe_dump({"episode_seconds": 0.2}))
    video = tmp_path / "episode.gif"
    options = ["--env-config", str(env_config), "--video", str(video)]
    code = evaluate.main(
        ["--policy", "random", "--episodes", "1", "--workers", "1", "--only", "shielded", *options]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert f"wrote {video} (random, shield on)" in out
    table = [line for line in out.splitlines() if line.startswith("|")]
    assert table and max(map(len, table)) <= 100
    from PIL import Image

    with Image.open(video) as gif:
        assert gif.n_frames >= 5
    mp4 = tmp_path / "episode.mp4"
    options[-1] = str(mp4)
    argv = ["--policy", "random", "zero", "--video-policy", "zero", "--episodes", "1"]
    assert evaluate.main([*argv, "--workers", "1", "--wide", *options]) == 0
    out = capsys.readouterr().out
    assert f"wrote {mp4} (zero, shield on)" in out
    assert "| track. err. m |" in out  # --wide: every column
    assert mp4.stat().st_size > 1000
    assert not list(tmp_path.rglob("*.png"))


def test_evaluate_refuses_a_model_of_another_env(tmp_path, capsys) -> None:
    import gymnasium as gym
    from stable_baselines3 import PPO

    PPO("MlpPolicy", gym.make("Pendulum-v1"), device="cpu").save(tmp_path / "pendulum.zip")
    assert evaluate.main(["--policy", str(tmp_path / "pendulum.zip")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("evaluate.py: error: ")
    assert "model was trained for observation_space" in err
    assert "\n" not in err
    assert evaluate.main(["--run", str(tmp_path / "nope")]) == 2
    assert "no such run folder" in capsys.readouterr().err


def test_paper_experiment_no_contact_trial_reproduces_fig8(tmp_path) -> None:
    """Fig. 8: Φ ≤ 0 throughout, a bounded evasion, and the way back to p_des."""
    rows, grouped = evaluation.evaluate(
        ["impedance"],
        paper.env_options("no_contact", tmp_path),
        {"gamma": paper.GAMMA},
        episodes=1,
        workers=1,
        p_des=paper.P_DES,
        progress=False,
    )
    shielded = {r["shielded"]: r for r in rows}
    assert shielded[True]["violations"] == 0
    assert shielded[False]["violations"] > 1000  # the hand sphere swallows p_des unshielded
    trace = grouped[("impedance", True)][0].trace
    phi, deviation, t = (np.asarray(trace[k]) for k in ("phi", "deviation", "time"))
    assert phi.max() <= 1e-6  # Φ ≤ 0 up to round-off (sampled law, margin 1 mm)
    assert 0.09 < deviation[(t > 5) & (t < 9)].max() < 0.2  # evades ≈ the 0.1 m overlap
    assert deviation[t > 13].max() < 2e-3  # back at p_des once the hand has left


def test_safety_totals_count_only_violations_before_the_first_premise_break() -> None:
    from safe_invariance_env.wrappers.safety_monitor import SafetyTotals

    def run(*steps):
        totals = SafetyTotals()
        for violation, broken in steps:
            totals.update(
                {
                    "violations": int(violation >= 0),
                    "limit_violations": 0,
                    "min_distance": -0.01 if violation >= 0 else 0.1,
                    "h_max": 0.01 if violation >= 0 else -0.1,
                    "first_violation_substep": violation,
                    "first_infeasible_substep": broken,
                },
                physics_steps=20,
            )
        return totals.violations_before_premise_break, totals.first_premise_break_step

    assert run((-1, -1), (-1, -1)) == (0, -1)
    assert run((-1, -1), (3, -1), (2, -1)) == (2, -1)  # violated, no premise ever broke
    assert run((-1, 5), (0, -1)) == (0, 0)  # premise broke first, then violated
    assert run((5, 5)) == (0, 0)  # same sub-step: the infeasible solve came first
    assert run((4, 5)) == (1, 0)  # violated one sub-step before the break
    assert run((-1, -1), (4, 5), (3, -1)) == (1, 1)  # after the break nothing counts


def test_safety_monitor_reports_episode_totals_in_sb3_and_gymnasium_vector_envs() -> None:
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    from safe_invariance_env.envs.factory import make_env

    def factory():
        return make_env({"episode_seconds": 0.1}, {"enabled": True})

    vec = DummyVecEnv([factory, factory])
    vec.reset()
    for step in range(5):
        _, _, dones, infos = vec.step(np.zeros((2, 7)))
        assert dones.all() == (step == 4)
    for info in infos:
        episode = info["safety_episode"]
        assert episode["env_steps"] == 5 and episode["physics_steps"] == 100
        assert episode["violations_before_premise_break"] == 0
        assert 0.0 <= episode["shield_active"] <= 1.0
        assert episode["clipped_actions"] == 0
    assert [t.env_steps for t in vec.get_attr("episode_totals")] == [0, 0]  # reset after done
    vec.close()
    envs = gym.vector.SyncVectorEnv([factory, factory])
    envs.reset(seed=0)
    for _ in range(5):
        *_, infos = envs.step(np.full((2, 7), 2.0))  # outside [-1, 1]: clipped by the env
    assert infos["_safety_episode"].all()
    assert (infos["safety_episode"]["physics_steps"] == 100).all()
    assert (infos["safety_episode"]["clipped_actions"] == 5).all()
    envs.close()


def test_evaluate_bad_shield_options_of_a_run_give_one_line(tmp_path, capsys) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "model.zip").write_bytes(b"not used")
    (run / "summary.json").write_text(json.dumps({"total_timesteps": 0, "interrupted": False}))
    (run / "config.yaml").write_text(yaml.safe_dump({"env": {}, "shield": {"solver": "nope"}}))
    assert evaluate.main(["--run", str(run), "--policy", "zero"]) == 2
    err = capsys.readouterr().err.strip()
    # the run's config.yaml is checked as --set checks it, and named
    expected = f"evaluate.py: error: {run / 'config.yaml'}: shield: unknown solver 'nope'; "
    assert err.startswith(f"{expected}available: active_set"), err
    assert "\n" not in err


def test_python_m_package_names_version_envs_commands_and_docs() -> None:
    import safe_invariance_env

    done = subprocess.run(
        [sys.executable, "-m", "safe_invariance_env"], capture_output=True, text=True, cwd=ROOT
    )
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert f"safe_invariance_env {safe_invariance_env.__version__}" in out
    assert "  SafeInvariance/PandaHuman-v0" in out
    for command in (
        "python train.py",
        "python evaluate.py",
        "python -m safe_invariance_env.paper",
        "python -m safe_invariance_env.bench",
    ):
        assert f"  {command} " in out
    assert "README.md" in out


@pytest.mark.parametrize("package", ["paper", "bench"])
def test_help_shows_the_real_program_name(package, capsys) -> None:
    import importlib

    main = importlib.import_module(f"safe_invariance_env.{package}.__main__").main
    with pytest.raises(SystemExit):
        main(["--help"])
    assert capsys.readouterr().out.startswith(f"usage: python -m safe_invariance_env.{package} ")


def test_the_shield_section_chooses_the_chain() -> None:
    """``shield.exact_chain`` reaches the InvarianceShield (default: the exact chain)."""
    from safe_invariance_env import InvarianceShield
    from safe_invariance_env.envs.factory import find_wrapper, make_env

    for options, exact in (({"enabled": True}, True), ({"exact_chain": False}, False)):
        env = make_env({}, options)
        assert find_wrapper(env, InvarianceShield).shield.exact_chain is exact
        env.close()


def test_kernels_compile_once_in_the_main_process_before_the_env_processes(
    tmp_path, monkeypatch, capsys
) -> None:
    pytest.importorskip("numba")
    import safe_invariance_env._jit as jit
    from safe_invariance_env.shield.backends import use_compiled

    if not use_compiled():
        pytest.skip("the numpy backend is forced (SAFE_INVARIANCE_BACKEND=numpy)")
    stepped: list[str] = []

    class Env:
        action_space = type("Space", (), {"sample": staticmethod(lambda: 0)})()

        def step(self, action) -> None:
            stepped.append("step")

        def close(self) -> None:
            stepped.append("close")

    cached = tmp_path / "cached.nbi"
    cached.write_bytes(b"")
    monkeypatch.setattr(jit, "cache_index", lambda kernel: cached)
    training._compile_before_workers(Env, 2)  # cached: the env processes load it
    assert stepped == [] and capsys.readouterr().err == ""
    monkeypatch.setattr(jit, "cache_index", lambda kernel: tmp_path / "absent.nbi")
    training._compile_before_workers(Env, 2)
    assert stepped == ["step", "close"]
    err = capsys.readouterr().err
    assert "compiling the env step and shield kernels once before the 2 env processes" in err


def test_ppo_lagrangian_trains_resumes_and_evaluates_from_the_same_commands(
    tmp_path, capsys
) -> None:
    from safe_invariance_env.controllers.lagrangian import is_lagrangian

    argv = ["--quiet", "--no-shield", "--name", "lag", "--set", f"runs_dir={tmp_path}"]
    options = ["algorithm=ppo_lagrangian", "lagrangian.cost_limit=0.5", "total_timesteps=128"]
    assert train.main([*argv, *options, *TINY_RUN]) == 0
    run = tmp_path / "lag"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["algorithm"] == "ppo_lagrangian" and summary["shielded"] is False
    assert summary["lagrangian"]["cost_limit"] == 0.5 and summary["lagrangian"]["lambda"] >= 0.0
    assert is_lagrangian(run / "model.zip") and is_lagrangian(run / "initial" / "model.zip")
    assert train.main(["--quiet", "--resume", str(run), "--total-timesteps", "192"]) == 0
    resumed = json.loads((run / "summary.json").read_text())
    assert resumed["total_timesteps"] == 192 and resumed["algorithm"] == "ppo_lagrangian"
    capsys.readouterr()
    episodes = ["--episodes", "1", "--workers", "1", "--only", "unshielded"]
    assert evaluate.main(["--run", str(run), "--policy", "zero", *episodes]) == 0
    assert "| ppo " in capsys.readouterr().out
    assert train.main([*argv, "--set", "algorithm=sac", *TINY_RUN]) == 2
    err = capsys.readouterr().err
    assert "algorithm: expected one of 'ppo', 'ppo_lagrangian', got 'sac'" in err


def test_seeds_trains_one_run_per_seed_and_writes_their_mean_and_ci(tmp_path, capsys) -> None:
    tiny = [item for item in TINY_RUN if not item.startswith("eval_episodes")]
    argv = ["--quiet", "--name", "many", "--seeds", "3", "5", "--set", f"runs_dir={tmp_path}"]
    assert train.main([*argv, "total_timesteps=64", "eval_episodes=1", *tiny]) == 0
    out = capsys.readouterr().out
    aggregate = json.loads((tmp_path / "many_seeds.json").read_text())
    assert aggregate["seeds"] == [3, 5]
    assert aggregate["runs"] == [str(tmp_path / "many_seed3"), str(tmp_path / "many_seed5")]
    summaries = [json.loads((tmp_path / f"many_seed{s}" / "summary.json").read_text())
                 for s in (3, 5)]  # fmt: skip
    seeds = [yaml.safe_load((tmp_path / f"many_seed{s}" / "config.yaml").read_text())["seed"]
             for s in (3, 5)]  # fmt: skip
    assert seeds == [3, 5]
    success = aggregate["eval_success_rate"]
    assert success["values"] == [s["eval_success_rate"] for s in summaries]
    assert success["mean"] == pytest.approx(np.mean(success["values"]))
    # two seeds: t(0.975, 1) = 12.706 times the standard error
    spread = np.std(success["values"], ddof=1) / np.sqrt(2)
    assert success["ci95"] == pytest.approx(12.7062 * spread, rel=1e-4)
    assert aggregate["total_timesteps"]["values"] == [64, 64]
    assert "2 seeds (mean ± 95% CI): eval success" in out
    assert out.count("seed 3: PPO 64 steps") == 1 and "seed 5: PPO 64 steps" in out
    for flags, message in (
        (["--seeds", "1", "--seed", "2"], "--seeds trains one run per seed; drop --seed"),
        (["--seeds", "1", "1"], "--seeds: expected different seeds, got [1, 1]"),
        (["--resume", "runs/x", "--seeds", "1"], "--resume takes the run's own config; drop "),
    ):
        with pytest.raises(SystemExit) as exit_info:
            train.parse_args(flags)
        assert exit_info.value.code == 2
        assert message in capsys.readouterr().err
