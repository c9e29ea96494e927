"""Figures of evaluated episodes (one traced episode over time, clearance histograms) and
of training runs (learning curves)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from safe_invariance_env.evaluation.episodes import Episode


def plot_episode(grouped: Mapping[tuple[str, bool], list[Episode]], policy: str, path: Path):
    """Clearance, Φ of the human rows and deviation over time, shielded vs unshielded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for shielded, style in ((True, "-"), (False, "--")):
        trace = grouped.get((policy, shielded), [Episode()])[0].trace
        if not trace:
            continue
        label = "shielded" if shielded else "unshielded"
        t = trace["time"]
        axes[0].plot(t, trace["clearance"], style, label=label)
        if shielded:
            axes[1].plot(t, trace["phi"], style, label=label)
        axes[2].plot(t, trace["deviation"], style, label=label)
    axes[0].axhline(0.0, color="k", lw=0.8)
    axes[0].set_ylabel("clearance to human (m)")
    axes[1].axhline(0.0, color="k", lw=0.8)
    axes[1].set_ylabel("Φ (human rows)")
    axes[2].set_ylabel("distance to target (m)")
    axes[2].set_xlabel("time (s)")
    axes[0].legend()
    axes[0].set_title(f"{policy}: one episode")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def plot_clearance_histograms(grouped: Mapping[tuple[str, bool], list[Episode]], path: Path):
    """Per-step clearance histograms, shielded vs unshielded, one panel per policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    policies = list(dict.fromkeys(policy for policy, _ in grouped))
    figure, axes = plt.subplots(1, len(policies), figsize=(4 * len(policies), 3.2), squeeze=False)
    for axis, policy in zip(axes[0], policies, strict=True):
        values = {
            shielded: np.concatenate([e.clearance for e in grouped[(policy, shielded)]])
            for shielded in (True, False)
            if grouped.get((policy, shielded))
        }
        bins = np.histogram_bin_edges(np.concatenate(list(values.values())), bins=60)
        for shielded, clearance in values.items():
            label = "shielded" if shielded else "unshielded"
            axis.hist(clearance, bins=bins, alpha=0.6, label=label)
        axis.set_yscale("log")
        axis.axvline(0.0, color="k", lw=0.8)
        axis.set_title(policy)
        axis.set_xlabel("clearance per env step (m)")
    axes[0][0].set_ylabel("env steps")
    axes[0][0].legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def plot_learning_curves(
    runs: Mapping[str, Sequence[Mapping[str, Any]]],
    path: Path,
    evaluations: Mapping[str, Mapping[str, Mapping[str, float]]] | None = None,
) -> None:
    """Return, success rate, shield activity, violations and premise breaks per training
    episode vs env steps (log scale, so the first rollouts show), one line per run (its
    ``episodes.jsonl`` records) on shared axes; each point is the mean over the last 5 % of
    the run's episodes (fewer at the start, :func:`~.curves.trailing_means`).
    ``evaluations[label]`` may hold the run's held-out evaluation as ``{"untrained": ...,
    "trained": ...}``, each a mapping of :data:`~.curves.CURVES` keys: drawn as markers at
    the first and the last env step, on the same evaluation seeds for both."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from safe_invariance_env.evaluation.curves import CURVES, episode_values, trailing_means

    figure, axes = plt.subplots(len(CURVES), 1, figsize=(8, 2.0 * len(CURVES)), sharex=True)
    for label, records in runs.items():
        finished = [r for r in records if "safety" in r and "return" in r]
        if not finished:
            continue
        steps = np.array([r["step"] for r in finished])
        values = [episode_values(r) for r in finished]
        window = max(len(finished) // 20, 1)
        colors = {}
        for axis, key in zip(axes, CURVES, strict=True):
            (line,) = axis.plot(
                steps, trailing_means([v[key] for v in values], window), label=label
            )
            colors[key] = line.get_color()
        for moment, (step, marker) in {
            "untrained": (steps[0], "o"),
            "trained": (steps[-1], "s"),
        }.items():
            evaluated = (evaluations or {}).get(label, {}).get(moment, {})
            for axis, key in zip(axes, CURVES, strict=True):
                if key in evaluated:
                    axis.plot(
                        step,
                        evaluated[key],
                        marker=marker,
                        color=colors[key],
                        linestyle="none",
                        label=f"{label}, {moment}, held-out seeds"
                        if key == "success_rate"
                        else None,
                    )
    for axis, title in zip(axes, CURVES.values(), strict=True):
        axis.set_ylabel(title, fontsize=8)
        axis.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    if evaluations:
        axes[list(CURVES).index("success_rate")].legend(fontsize=7)
    axes[-1].set_xscale("log")
    axes[0].set_title(
        "training episodes (mean over the last 5 % of each run's episodes); markers: evaluation",
        fontsize=9,
    )
    axes[-1].set_xlabel("env steps")
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)
