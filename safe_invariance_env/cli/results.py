"""The tables README.md cites, generated from the measurement files in ``results/``.

Every number a table shows comes from a JSON file of ``results/`` that a command wrote,
never from a hand (the commands and conditions: ``results/README.md``):

* ``safety.json``: ``evaluate.py --policy impedance zero random adversarial --episodes 10
  --seed 1000 --json results/safety.json``;
* ``training.json``: ``train.py``'s ``runs/<name>/summary.json`` (the default config), copied;
* ``bench.json``: ``python -m safe_invariance_env.bench --json results/bench.json``;
* ``study.json``: ``python -m safe_invariance_env.cli.study --physics-steps 1000000 --mode
  sampled paper --json results/study.json``;
* ``paper_examples.json``, ``paper_examples_paper_law.json``: ``python -m
  safe_invariance_env.paper --json PATH`` (the second with ``--mode paper``);
* ``paper_experiment.json``: ``evaluate.py --preset paper-experiment --json PATH``;
* ``census.json``: ``python -m safe_invariance_env.cli.census --scenario default --seeds 20
  --first-seed 100 --json results/census.json``;
* ``push_budget.json``: ``python -m safe_invariance_env.cli.push_budget --seeds 0 1 2 --json
  results/push_budget.json``;
* ``model_error.json``: ``python -m safe_invariance_env.cli.model_error --json
  results/model_error.json``;
* ``iso_15066.json``: ``evaluate.py --policy impedance zero random adversarial --episodes 10
  --seed 1000 --iso-15066 --json results/iso_15066.json``;
* ``tests.json``: ``python -m safe_invariance_env.cli.results --record-pytest LOG`` (the
  last line of a ``pytest`` run's output).

``python -m safe_invariance_env.cli.results`` prints each table; ``--write`` puts them into
README.md and the pages of ``docs/`` between ``<!-- results:NAME -->`` and
``<!-- /results:NAME -->``; ``tests/test_docs.py`` fails when a table there differs from
what this prints from the committed files.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from safe_invariance_env.cli.common import program, stderr_line
from safe_invariance_env.errors import SafeInvarianceError

#: The module ``python -m`` runs.
MODULE = "safe_invariance_env.cli.results"
ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "results"
#: The documents whose marked tables this module writes.
DOCUMENTS = (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")))


class ResultsError(SafeInvarianceError):
    """A results file is missing or lacks a key a table needs."""


def _load(folder: Path, name: str) -> dict[str, Any]:
    path = folder / name
    if not path.is_file():
        raise ResultsError(f"{path}: missing (its command is in cli/results.py's docstring)")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ResultsError(f"{path}: not JSON ({error.msg}, line {error.lineno})") from None
    if not isinstance(data, dict):
        raise ResultsError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def _minutes(seconds: float) -> str:
    return f"{seconds / 60:.1f} min"


def summary_table(folder: Path = RESULTS) -> str:
    """README's results table: safety (scripted nominal controllers, shielded and not), RL
    (the default PPO run and its unshielded twin) and speed (the benchmark's ratios)."""
    safety = _load(folder, "safety.json")["results"]
    training = _load(folder, "training.json")
    bench = _load(folder, "bench.json")["targets"]
    tests = _load(folder, "tests.json")
    perturbed = _load(folder, "model_error.json")
    on = [row for row in safety if row["shielded"]]
    off = [row for row in safety if not row["shielded"]]
    policies = ", ".join(row["policy"] for row in on)
    episodes = on[0]["episodes"]

    def total(rows: list[dict[str, Any]], key: str) -> int:
        return sum(int(row[key]) for row in rows)

    twin = training.get("unshielded", {})

    def violating(run: dict[str, Any]) -> int:
        return int(
            run["training_safety"]["violations"] + run["training_safety"]["limit_violations"]
        )

    steps = training["total_timesteps"]
    rows = [
        ("**Safety**: violating physics steps, true constraints "
         f"({policies}; {episodes} episodes each)",
         f"{total(on, 'violations') + total(on, 'limit_violations'):,}",
         f"{total(off, 'violations') + total(off, 'limit_violations'):,}",
         "`results/safety.json`"),
        ("of them with no earlier premise break (the guarantee says 0)",
         f"{total(on, 'violations_without_premise_break'):,}",
         f"{total(off, 'violations_without_premise_break'):,}", ""),
        ("closest approach to the human (m; < 0: inside)",
         f"{min(row['min_clearance'] for row in on):+.3f}",
         f"{min(row['min_clearance'] for row in off):+.3f}", ""),
        ("**Model error**: a plant off the model by ±10 % in mass and inertia, ±5 % in "
         "motor constant, with friction (`plant_perturbation`): violating physics steps with "
         "no earlier premise break, the bound on the MuJoCo / Pinocchio model",
         " / ".join(f"{study['violations_without_premise_break']:,}"
                    for study in perturbed["bounded"].values()),
         "—", "`results/model_error.json`"),
        ("physics steps counted (each model)",
         " / ".join(f"{study['physics_steps']:,}" for study in perturbed["bounded"].values()),
         "", ""),
        ("the same episodes told no model error: violating physics steps, all",
         " / ".join(f"{part['violations']:,}" for part in perturbed["unbounded"].values()),
         "", ""),
        (f"**RL**: PPO success on {training['eval_episodes']} held-out goals "
         f"({steps:,} env steps)",
         f"{training['eval_success_rate']:.2f}",
         f"{twin['eval_success_rate']:.2f}" if twin else "—",
         "`results/training.json`"),
        ("violating physics steps in training (human and limits)",
         f"{violating(training):,}", f"{violating(twin):,}" if twin else "—", ""),
        ("training time (2 cores; conditions in `results/README.md`)",
         _minutes(training["train_seconds"]),
         _minutes(twin["train_seconds"]) if twin else "—", ""),
        ("**Speed**: PandaHuman-v1 env steps/s, shielded ÷ unshielded",
         f"{bench['shielded_throughput_ratio']['value']:.2f}", "1", "`results/bench.json`"),
        ("shielded physics step ÷ bare `mj_step`",
         f"{bench['shielded_physics_step_over_mj_step']['value']:.1f}×", "", ""),
        ("**Tests**: how long the default suite takes (numba compile included)",
         f"{tests['passed'] + tests['failed']} tests, {_minutes(tests['seconds'])}", "",
         "`results/tests.json`"),
    ]  # fmt: skip
    lines = ["| | shielded | unshielded | from |", "|---|---|---|---|"]
    lines += [f"| {what} | {a} | {b} | {source} |" for what, a, b, source in rows]
    return "\n".join(lines)


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def safety_table(folder: Path = RESULTS) -> str:
    """Each scripted nominal controller, shielded and not: violating physics steps (true
    constraints: human and joint/speed limits), those with no earlier premise break, the
    closest approach, how often the shield corrected, success."""
    rows = []
    for row in _load(folder, "safety.json")["results"]:
        rows.append((
            f"`{row['policy']}`", "on" if row["shielded"] else "off",
            f"{row['control_hz']:.0f}", f"{row['episodes']}", f"{row['physics_steps']:,}",
            f"{row['violations']:,}", f"{row['limit_violations']:,}",
            f"{row['violations_without_premise_break']:,}",
            f"{row['episodes_with_violation']}", f"{row['min_clearance']:+.4f}",
            f"{row['mean_shield_active']:.3f}" if row["shielded"] else "—",
            f"{row['episodes_with_infeasible']}", f"{row['success_rate']:.2f}",
            f"{row['mean_return']:.0f}",
        ))  # fmt: skip
    header = ("policy", "shield", "control Hz", "episodes", "physics steps",
              "violating steps (human)", "limit violations",
              "all violating steps with no earlier premise break", "episodes violated",
              "closest approach (m)", "shield active", "episodes with an infeasible step",
              "success", "return")  # fmt: skip
    return _table(header, rows)


def training_table(folder: Path = RESULTS) -> str:
    """The default ``train.py`` run: training budget and safety, evaluation on held-out
    goals, against its untrained policy."""
    run = _load(folder, "training.json")
    train, initial = run["training_safety"], run.get("eval_initial", {})
    first, last = run["eval_seeds"]
    held_out = f"{run['eval_episodes']} goals, seeds {first}–{last}"
    rows = [
        ("env steps (policy steps of 20 ms)", f"{run['total_timesteps']:,}", "—"),
        ("training episodes / physics steps",
         f"{train['episodes']:,} / {train['physics_steps']:,}", "—"),
        ("violating physics steps in training (no earlier premise break)",
         f"{train['violations'] + train['limit_violations']:,} "
         f"({train['violations_without_premise_break']:,})", "—"),
        ("training episodes with an infeasible step / a premise break",
         f"{train['episodes_with_infeasible']} / {train['episodes_with_premise_break']}", "—"),
        ("training success, first → last 10 % of episodes",
         f"{run['training_first_10pct']['success_rate']:.2f} → "
         f"{run['training_last_10pct']['success_rate']:.2f}", "—"),
        ("training time (conditions in `results/README.md`)",
         _minutes(run["train_seconds"]), "—"),
        (f"eval success ({held_out})", f"{run['eval_success_rate']:.2f}",
         f"{initial['success_rate']:.2f}" if "success_rate" in initial else "—"),
        ("eval return (a random policy's)",
         f"{run['eval_return_trained']:.0f} ({run['eval_return_random']:.0f})",
         f"{initial['return']:.0f}" if "return" in initial else "—"),
        ("eval violating physics steps (no earlier premise break)",
         f"{run['eval_violations']:,} ({run['eval_violations_without_premise_break']:,})",
         f"{initial['violations']:,}" if "violations" in initial else "—"),
        ("fraction of physics steps the shield corrected (eval)",
         f"{run['eval_shield_active']:.3f}",
         f"{initial['shield_active']:.3f}" if "shield_active" in initial else "—"),
    ]  # fmt: skip
    return _table(("", "trained policy", "untrained policy"), rows)


def study_table(folder: Path = RESULTS) -> str:
    """The long study, one row per shield law: physics steps counted before each episode's
    first premise break, violations among them, the worst true h, the episodes cut."""
    rows = []
    for mode, report in _load(folder, "study.json").items():
        breaks = ", ".join(f"{n} {reason}" for reason, n in report["premise_breaks"].items())
        worst = "—" if report["worst_h"] is None else f"{report['worst_h']:+.3e}"
        rows.append((
            f"`{mode}`", f"{report['physics_steps']:,}", f"{report['episodes']}",
            f"{report['violations_without_premise_break']:,}", worst,
            f"{report['episodes_cut_by_premise_break']} ({breaks or 'none'})",
            f"{report['infeasible_episodes']}",
        ))  # fmt: skip
    header = ("mode", "physics steps, no premise break", "episodes",
              "violating steps, no earlier premise break", "worst true h",
              "episodes cut by a premise break", "episodes with an infeasible step")  # fmt: skip
    return _table(header, rows)


def census_table(folder: Path = RESULTS) -> str:
    """The infeasibility census of the default env: per nominal controller, episodes and
    those with an infeasible physics step, with the causes of their first."""
    report = _load(folder, "census.json")
    causes = report["causes"]
    rows = [
        (f"`{name}`", f"{episodes}", f"{report['infeasible_episodes'][name]}")
        for name, episodes in report["episodes"].items()
    ]
    total = sum(report["episodes"].values())
    rows.append(("all", f"{total}", f"{sum(report['infeasible_episodes'].values())}"))
    table = _table(("controller", "episodes", "episodes with an infeasible step"), rows)
    named = ", ".join(f"{n} {cause}" for cause, n in causes.items()) or "none"
    return f"{table}\n\nCauses of the first infeasible step: {named}."


def push_budget_table(folder: Path = RESULTS) -> str:
    """P4's push budget per seed: T per joint (N·m), joint 2's spare at the cylinder's edge
    and the configurations near it, the push within T (N); then the smallest T over the
    seeds and what PandaHuman-v1 declares."""
    report = _load(folder, "push_budget.json")

    def torques(values: Sequence[float]) -> str:
        return ", ".join(f"{value:.2f}" for value in values)

    rows = [
        (f"{row['seed']}", torques(row["joint_torque"]), f"{row['edge']:.2f}",
         f"{row['edge_samples']:,}", f"{row['force']:.2f}")
        for row in report["per_seed"]
    ]  # fmt: skip
    rows.append(("smallest", torques(report["joint_torque_min"]), "", "", ""))
    low, high = report["push_magnitude"]
    rows.append(("PandaHuman-v1 declares", torques(report["declared"]),
                 f"its pushes put ≤ {report['largest_push_torque']:.2f}", "",
                 f"pushes {low:g}–{high:g}"))  # fmt: skip
    header = ("seed", "T per joint (N·m)", "joint 2 at the edge (N·m)",
              "configurations near the edge", "push within T (N)")  # fmt: skip
    return _table(header, rows)


def model_error_table(folder: Path = RESULTS) -> str:
    """P1′ on PandaHuman-v1 with ``plant_perturbation``: per shield model, the bounded
    study (violations with no earlier premise break) and the same episodes told no model
    error (every violation, the premise named); then the impedance controller's cost."""
    report = _load(folder, "model_error.json")
    rows = []
    for robot, study in report["bounded"].items():
        breaks = ", ".join(f"{n} {r}" for r, n in study["premise_breaks"].items()) or "none"
        rows.append((
            f"{robot}, with the bound", f"{study['physics_steps']:,}", f"{study['episodes']}",
            f"{study['violations_without_premise_break']:,}", "—", breaks,
        ))  # fmt: skip
    for robot, part in report["unbounded"].items():
        breaks = ", ".join(f"{n} {r}" for r, n in part["premise_breaks"].items()) or "none"
        rows.append((
            f"{robot}, told no model error", f"{part['physics_steps']:,} (whole episodes)",
            f"{part['episodes']}", f"{part['violations_without_premise_break']:,}",
            f"{part['violations']:,} in {part['episodes_with_violation']} episodes", breaks,
        ))  # fmt: skip
    header = ("shield model", "physics steps", "episodes",
              "violating steps, no earlier premise break", "violating steps, all",
              "episodes with a premise break, by reason")  # fmt: skip
    perturbation = ", ".join(f"{k} {v:g}" for k, v in report["plant_perturbation"].items())
    cost = report["cost"]
    lines = [
        f"{name.replace('_', ' ')}: success {row['success_rate']:.2f} over {row['episodes']} "
        f"episodes, shield active {row['mean_shield_active']:.3f}, mean tracking error "
        f"{row['mean_tracking_error'] * 1000:.1f} mm"
        for name, row in cost.items()
    ]
    return (
        f"Plant perturbation: {perturbation}.\n\n{_table(header, rows)}\n\n"
        f"Impedance controller, shielded — {'; '.join(lines)}."
    )


def iso_15066_table(folder: Path = RESULTS) -> str:
    """The evaluation's rows in ISO/TS 15066's terms (``evaluation.separation_table``)."""
    from safe_invariance_env.evaluation.separation import separation_table

    rows = _load(folder, "iso_15066.json")["results"]
    if not any("iso_15066" in row for row in rows):
        raise ResultsError("iso_15066.json: no row has the key 'iso_15066'")
    return separation_table(rows)


def paper_examples_table(folder: Path = RESULTS) -> str:
    """Examples 2–3 of the paper (ẋ = u, h = 9 + cos 2πt − x₁ ≤ 0), by law: the largest h
    after the trajectory entered the admissible set, V and max |x₂| (Fig. 5)."""
    rows = []
    for name in ("paper_examples.json", "paper_examples_paper_law.json"):
        run = _load(folder, name)
        for row in run["rows"]:
            rows.append((
                row["example"].removeprefix("Example "), f"`{run['mode']}`", row["control"],
                f"{row['max_h_after_entry']:+.2e}", f"{row['max_V']:.0f}",
                f"[{row['V_last_10s_min']:.0f}, {row['V_last_10s_max']:.0f}]",
                f"{row['max_abs_x2']:.1f}",
            ))  # fmt: skip
    header = ("example", "law", "control", "max h after entry", "max V", "V over last 10 s",
              "max \\|x₂\\|")  # fmt: skip
    return _table(header, rows)


def paper_experiment_table(folder: Path = RESULTS) -> str:
    """The paper's experiment (Sec. V, Figs. 8–9) on the Panda: both trials, shielded and
    not."""
    rows = []
    for row in _load(folder, "paper_experiment.json")["results"]:
        trial = row["policy"].removeprefix("impedance (").removesuffix(")").replace("_", " ")
        seconds = row["physics_steps"] / row["control_hz"]
        rows.append((
            f"{trial} ({seconds:.0f} s)", "on" if row["shielded"] else "off",
            f"{row['violations']:,}", f"{row['limit_violations']:,}",
            f"{row['min_clearance']:+.4f}",
            f"{row['max_phi']:+.1e}" if "max_phi" in row else "—",
            f"{row['max_deviation']:.3f}",
        ))  # fmt: skip
    header = ("trial", "shield", "human-sphere violations (physics steps)",
              "joint/speed-limit violations", "min clearance (m)", "max Φ",
              "max ‖p − p_des‖ after 1 s (m)")  # fmt: skip
    return _table(header, rows)


def bench_calls_table(folder: Path = RESULTS) -> str:
    """The shield's time per call (``TorqueShield.from_data``: MjData → τ_c), by row count,
    backend and solver: p50 / p99 / max µs, and the model read within it."""
    rows = []
    for row in _load(folder, "bench.json")["shield_call"]:
        total, model = row["total"], row["model"]
        rows.append((
            f"{row['rows']}", row["backend"], f"`{row['solver']}`",
            f"{total['median_us']:.1f} / {total['p99_us']:.0f} / {total['max_us']:.0f}",
            f"{model['median_us']:.1f}", f"{row['corrected_fraction']:.2f}",
            f"{row['infeasible_fraction']:.3f}",
        ))  # fmt: skip
    header = ("rows", "backend", "solver", "call µs, p50 / p99 / max",
              "model read µs (median)", "corrected", "infeasible")  # fmt: skip
    return _table(header, rows)


def bench_latency_table(folder: Path = RESULTS) -> str:
    """The shield's time per physics step inside PandaHuman-v1's env step, from the
    wrappers' histograms: per variant of the throughput section and per count of
    shielded envs in one process (p50 / p99 / max µs), and the row growth's exponent."""
    report = _load(folder, "bench.json")
    rows = []
    for name, variant in report["throughput"].items():
        if isinstance(variant, dict) and "shield_latency" in variant:
            rows.append(("throughput rounds", f"`{name}`", "1", _tail(variant["shield_latency"]),
                         f"{variant['steps_per_s']:,.0f}"))  # fmt: skip
    for entry in report["scaling"]["envs"]:
        rows.append(("envs round-robin", "`compiled:active_set`", f"{entry['envs']}",
                     _tail(entry["shield_latency"]), f"{entry['steps_per_s']:,.0f}"))  # fmt: skip
    header = ("run", "shield", "envs in the process", "per physics step µs, p50 / p99 / max",
              "env steps/s (the process)")  # fmt: skip
    growth = report["scaling"].get("row_growth")
    said = (
        ""
        if growth is None
        else f"\n\nOne compiled call's median grows as rows^{growth:.2f} from 10 to 400 rows."
    )
    return _table(header, rows) + said


def _tail(latency: Mapping[str, Any]) -> str:
    """p50 / p99 / max of a ``LatencyHistogram.summary``, µs."""
    return f"{latency['p50_us']:.1f} / {latency['p99_us']:.1f} / {latency['max_us']:.0f}"


def bench_targets_table(folder: Path = RESULTS) -> str:
    """Every target the benchmark checks: measured value, limit, stretch, met."""
    rows = []
    for name, target in _load(folder, "bench.json")["targets"].items():
        stretch = target.get("stretch")
        rows.append((
            f"`{name}`", f"{target['value']:.3g}", f"{target['limit']:.3g}",
            "yes" if target["met"] else "**no**",
            "—" if stretch is None else f"{stretch:.3g}",
            "—" if target.get("stretch_met") is None else
            ("yes" if target["stretch_met"] else "no"),
        ))  # fmt: skip
    return _table(("target", "measured", "limit", "met", "stretch", "stretch met"), rows)


def bench_conditions(folder: Path = RESULTS) -> str:
    """The machine and budget the benchmark file was measured with."""
    meta = _load(folder, "bench.json")["meta"]
    load = meta["load_average_before"]
    return (
        f"{meta['cpus']} CPUs, {meta['machine']}, Python {meta['python']}, numpy "
        f"{meta['numpy']}, MuJoCo {meta['mujoco']}; load average before the run "
        f"{load[0]:.1f}; the run took {_minutes(meta['seconds'])}."
    )


#: Every generated table by the name its markers carry.
TABLES: dict[str, Callable[[Path], str]] = {
    "summary": summary_table,
    "safety": safety_table,
    "training": training_table,
    "study": study_table,
    "census": census_table,
    "push_budget": push_budget_table,
    "model_error": model_error_table,
    "iso_15066": iso_15066_table,
    "paper_examples": paper_examples_table,
    "paper_experiment": paper_experiment_table,
    "bench_calls": bench_calls_table,
    "bench_targets": bench_targets_table,
    "bench_latency": bench_latency_table,
    "bench_conditions": bench_conditions,
}

_BLOCK = re.compile(r"(<!-- results:(\w+) -->\n)(.*?)(<!-- /results:\2 -->)", re.DOTALL)


def table(name: str, folder: Path = RESULTS) -> str:
    """The table ``name`` of :data:`TABLES` made from ``folder``; a results file that lacks a
    key the table needs is a :class:`ResultsError` naming the table and the key."""
    if name not in TABLES:
        raise ResultsError(f"unknown results table {name!r}; known: {sorted(TABLES)}")
    try:
        return TABLES[name](folder)
    except KeyError as missing:
        raise ResultsError(
            f"table {name!r}: a file in {folder} lacks the key {missing.args[0]!r} (written by "
            "another version of its command? re-run it: results/README.md)"
        ) from None


def rewrite(text: str, folder: Path = RESULTS) -> str:
    """``text`` with every marked table replaced by what :data:`TABLES` makes of ``folder``."""

    def fill(match: re.Match[str]) -> str:
        return f"{match.group(1)}{table(match.group(2), folder)}\n{match.group(4)}"

    return _BLOCK.sub(fill, text)


def record_pytest(log: Path, out: Path) -> dict[str, Any]:
    """The counts and seconds of a pytest run's last summary line, written to ``out``."""
    lines = [line for line in log.read_text().splitlines() if " in " in line and "passed" in line]
    if not lines:
        raise ResultsError(f"{log}: no pytest summary line ('N passed ... in S s') found")
    last = lines[-1]
    passed = re.search(r"(\d+) passed", last)
    seconds = re.search(r" in ([\d.]+)s", last)
    if passed is None or seconds is None:
        raise ResultsError(f"{log}: cannot read the summary line {last!r}")
    record = {
        "command": ".venv/bin/python -m pytest",
        "passed": int(passed.group(1)),
        "failed": int(m.group(1)) if (m := re.search(r"(\d+) failed", last)) else 0,
        "seconds": float(seconds.group(1)),
    }
    out.write_text(json.dumps(record, indent=1) + "\n")
    return record


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog=program(MODULE),
        description="Print (or --write into README.md) the tables generated from results/.",
    )
    parser.add_argument("--results", type=Path, default=RESULTS, help="the results folder")
    parser.add_argument("--write", action="store_true", help="rewrite the marked tables")
    parser.add_argument("--record-pytest", type=Path, metavar="LOG",
                        help="write results/tests.json from a pytest run's output")  # fmt: skip
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        if args.record_pytest is not None:
            print(json.dumps(record_pytest(args.record_pytest, args.results / "tests.json")))
            return 0
        if args.write:
            for document in DOCUMENTS:
                document.write_text(rewrite(document.read_text(), args.results))
        for name in TABLES:
            print(f"{name}:\n{table(name, args.results)}\n")
    except SafeInvarianceError as error:
        stderr_line(program(MODULE), f"error: {error}")
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
