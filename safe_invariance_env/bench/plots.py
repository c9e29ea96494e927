"""The benchmark's scaling figure: the shield's time against rows and envs per process."""

from __future__ import annotations

from pathlib import Path
from typing import Any

#: Tick marks of a log axis that spans less than a decade (µs).
_ROUND_TICKS = (1, 2, 5, 10, 20, 30, 50, 100, 200, 300, 500, 1000, 2000, 5000)


def plot_scaling(report: dict[str, Any], path: Path) -> None:
    """Log-log: (left) one shield call's p50 / p99 / max per row count, compiled and numpy
    ``active_set`` (section 1); (right) the shield's time per physics step inside the env,
    p50 / p99 / max, against shielded envs per process (section 5), if measured."""
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = report["scaling"].get("envs", [])
    fig, axes = plt.subplots(1, 2 if envs else 1, figsize=(10 if envs else 5.5, 4), squeeze=False)
    left = axes[0, 0]
    styles = {"median_us": ("-", "p50"), "p99_us": ("--", "p99"), "max_us": (":", "max")}
    for backend, colour in (("compiled", "tab:blue"), ("numpy", "tab:orange")):
        cells = sorted(
            (r for r in report["shield_call"]
             if r["backend"] == backend and r["solver"] == "active_set"),
            key=lambda r: r["rows"],
        )  # fmt: skip
        rows = [r["rows"] for r in cells]
        for key, (line, label) in styles.items():
            if cells and key in cells[0]["total"]:
                left.plot(rows, [r["total"][key] for r in cells], line, color=colour,
                          marker="o", label=f"{backend} {label}")  # fmt: skip
    left.set(xscale="log", yscale="log", xlabel="constraint rows", ylabel="one shield call (µs)",
             title="shield call vs rows (Panda, active_set)")  # fmt: skip
    left.grid(True, which="both", alpha=0.3)
    infeasible = {r["rows"]: r.get("infeasible_fraction", 0.0) for r in report["shield_call"]
                  if r["backend"] == "compiled" and r["solver"] == "active_set"}  # fmt: skip
    said = ", ".join(f"{rows}: {100 * share:.1f} %" for rows, share in sorted(infeasible.items())
                     if share > 0)  # fmt: skip
    if said:  # the tail of those row counts is the slack-QP fallback, which runs in Python
        left.text(0.02, 0.02, f"infeasible steps (Python fallback) — {said}",
                  transform=left.transAxes, fontsize=7)  # fmt: skip
    left.legend(fontsize=8)
    if envs:
        right = axes[0, 1]
        counts = [r["envs"] for r in envs]
        for call_key, (line, label) in styles.items():
            key = "p50_us" if call_key == "median_us" else call_key  # the histogram's names
            right.plot(counts, [r["shield_latency"][key] for r in envs], line,
                       color="tab:blue", marker="o", label=label)  # fmt: skip
        right.set(xscale="log", yscale="log", xlabel="shielded envs in one process",
                  ylabel="shield per physics step (µs)",
                  title="inside PandaHuman-v1's env step (compiled)")  # fmt: skip
        lowest = min(r["shield_latency"]["p50_us"] for r in envs)
        right.set_ylim(bottom=0.8 * lowest)  # the p50 line clear of the axis, a tick below
        right.set_xticks(counts, [str(c) for c in counts])
        right.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        right.yaxis.set_major_locator(matplotlib.ticker.FixedLocator(_ROUND_TICKS))
        right.yaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
        right.yaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        right.grid(True, which="both", alpha=0.3)
        right.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
