"""train.py and evaluate.py end to end on tiny budgets, their outputs and their errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from safe_invariance_env import evaluation
from safe_invariance_env.evaluation import paper
from safe_invariance_env.scripts import evaluate, train

ROOT = Path(__file__).resolve().parents[1]
SHORT_ENV = {"episode_seconds": 0.4}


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
    assert config["env"] == {"episode_seconds": 0.5}
    assert config["shield"]["enabled"] is True
    summary = json.loads((run / "summary.json").read_text())
    safety = summary["training_safety"]
    assert safety["physics_steps"] == 128 * 20
    assert safety["violations"] == 0
    assert safety["limit_violations"] == 0
    # the trained model loads back as a policy for the same env
    from safe_invariance_env.agents import make_controller
    from safe_invariance_env.envs.factory import make_env

    policy = make_controller(str(run), make_env(config["env"], None))
    assert policy(np.zeros(29)).shape == (7,)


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
        (["--set", "shield.gama=-5"], "shield: unknown option(s) ['gama']"),
        (["--set", "shield.margin=-0.1"], "margin: expected a distance >= 0 m"),
    ],
)
def test_train_bad_inputs_give_one_clear_line(argv, message, capsys, tmp_path) -> None:
    assert train.main([*argv, "--set", f"runs_dir={tmp_path}"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("train.py: error: ")
    assert message in err
    assert "\n" not in err
    assert not list(tmp_path.iterdir())  # nothing was started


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
        ]
    )
    assert code == 0
    assert "| policy" in capsys.readouterr().out
    results = json.loads(out_json.read_text())["results"]
    assert [(r["policy"], r["shielded"]) for r in results] == [
        ("zero", True),
        ("zero", False),
        ("adversarial", True),
        ("adversarial", False),
    ]
    for row in results:
        assert tuple(row) == evaluation.RESULT_KEYS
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


def test_evaluate_writes_a_gif_and_an_mp4(tmp_path) -> None:
    env_config = tmp_path / "env.yaml"
    env_config.write_text(yaml.safe_dump({"episode_seconds": 0.2}))
    video = tmp_path / "episode.gif"
    options = ["--env-config", str(env_config), "--plots", str(tmp_path), "--video", str(video)]
    code = evaluate.main(
        ["--policy", "random", "--episodes", "1", "--workers", "1", "--only", "shielded", *options]
    )
    assert code == 0
    from PIL import Image

    with Image.open(video) as gif:
        assert gif.n_frames >= 5
    mp4 = tmp_path / "episode.mp4"
    options[-1] = str(mp4)
    assert evaluate.main(["--policy", "zero", "--episodes", "1", "--workers", "1", *options]) == 0
    assert mp4.stat().st_size > 1000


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
    from safe_invariance_env.envs.safety_monitor import SafetyTotals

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
    assert [t.env_steps for t in vec.get_attr("episode_totals")] == [0, 0]  # reset after done
    vec.close()
    envs = gym.vector.SyncVectorEnv([factory, factory])
    envs.reset(seed=0)
    for _ in range(5):
        *_, infos = envs.step(np.zeros((2, 7)))
    assert infos["_safety_episode"].all()
    assert (infos["safety_episode"]["physics_steps"] == 100).all()
    envs.close()


def test_evaluate_bad_shield_options_of_a_run_give_one_line(tmp_path, capsys) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "model.zip").write_bytes(b"not used")
    (run / "config.yaml").write_text(yaml.safe_dump({"env": {}, "shield": {"solver": "nope"}}))
    assert evaluate.main(["--run", str(run), "--policy", "zero"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("evaluate.py: error: unknown solver 'nope'; available: active_set")
    assert "\n" not in err
