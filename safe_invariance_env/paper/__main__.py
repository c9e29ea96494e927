"""Reproduce the paper's Examples 1–3 and draw Fig. 3 and Fig. 5.

    python -m safe_invariance_env.paper [--out figures] [--duration 60] [--dt 1e-3] [--json PATH]

Prints the table of Examples 2–3 (max h after t_inv, V, |x₂|), writes three PNGs and, with
``--json``, the table's rows. Installed as ``safe-invariance-paper``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tqdm import tqdm

from safe_invariance_env.cli.common import add_json, write_json
from safe_invariance_env.core.invariance import (
    MODES,
    corrective_pseudo_input,
    invariance_function,
)
from safe_invariance_env.paper.examples import (
    EXAMPLE2,
    EXAMPLE3,
    V_MAX,
    VARIANTS,
    IntegratorExample,
    IntegratorRun,
    simulate,
)

LABELS = {
    "nominal": "nominal only",
    "invariance": "corrective control (36)",
    "theorem3": "Theorem 3",
}
COLORS = {"nominal": "0.55", "invariance": "tab:red", "theorem3": "tab:blue"}


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m safe_invariance_env.paper",
        description="Reproduce the paper's Examples 1-3 and draw Fig. 3 and Fig. 5.",
    )
    parser.add_argument("--out", type=Path, default=Path("figures"), help="folder for the PNGs")
    parser.add_argument("--duration", type=float, default=60.0, help="simulated time in s")
    parser.add_argument("--dt", type=float, default=1e-3, help="sample period in s")
    parser.add_argument("--mode", choices=MODES, default="sampled", help="pseudo-input law")
    add_json(parser, "write the table's rows here")
    args = parser.parse_args(argv)
    if not 0 < args.dt <= args.duration:
        parser.error(
            f"--dt: expected 0 < dt <= --duration, got dt={args.dt}, duration={args.duration}"
        )
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Run Examples 1–3, print the table and write the figures; exit status 0, 2 on bad
    input."""
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    print(f"Example 1 -> {plot_example1(args.out / 'example1.png', args.dt)}")
    jobs = [(ex, variant) for ex in (EXAMPLE2, EXAMPLE3) for variant in VARIANTS]
    runs: dict[tuple[str, str], IntegratorRun] = {}
    for example, variant in tqdm(jobs, desc="Examples 2-3", unit="run"):
        runs[example.name, variant] = simulate(
            example, variant, mode=args.mode, dt=args.dt, duration=args.duration
        )
    rows = [table_row(name, variant, run) for (name, variant), run in runs.items()]
    print(
        f"\n{'example':<10} {'control':<24} {'max h (t>=t_inv)':>17} {'max V':>9} "
        f"{'V, last 10 s':>18} {'max |x2|':>9}"
    )
    for row in rows:
        late = f"[{row['V_last_10s_min']:.0f}, {row['V_last_10s_max']:.0f}]"
        print(
            f"{row['example']:<10} {row['control']:<24} {row['max_h_after_entry']:>+17.3e} "
            f"{row['max_V']:>9.1f} {late:>18} {row['max_abs_x2']:>9.2f}"
        )
    for example in (EXAMPLE2, EXAMPLE3):
        path = args.out / f"{example.name.lower().replace(' ', '')}.png"
        plot_integrator_example(example, runs, path)
        print(f"{example.name} -> {path}")
    if args.json is not None:
        settings = {"mode": args.mode, "dt": args.dt, "duration": args.duration}
        write_json(args.json, {"command": "python -m safe_invariance_env.paper", **settings,
                               "rows": rows})  # fmt: skip
    return 0


def table_row(name: str, variant: str, run: IntegratorRun) -> dict[str, float | str]:
    """One row of the printed table: the largest h after the trajectory entered the
    admissible set (checked between samples), V's maximum and range over the last 10 s,
    and max |x₂|."""
    late = run.V[-min(len(run.V), round(10.0 / run.dt)) :]
    return {
        "example": name,
        "variant": variant,
        "control": LABELS[variant],
        "max_h_after_entry": float(run.h_between_samples()[run.entry_index() :].max()),
        "max_V": float(run.V.max()),
        "V_last_10s_min": float(late.min()),
        "V_last_10s_max": float(late.max()),
        "max_abs_x2": float(np.abs(run.x[:, 1]).max()),
    }


def plot_example1(path: Path, dt: float, gamma: float = -2.0) -> Path:
    """Fig. 3: admissible and invariant sets of ÿ = u, y ≤ 0, with sampled trajectories."""
    ydot = np.linspace(-2.0, 2.5, 450)
    y = np.linspace(-2.0, 1.0, 300)
    Y, YD = np.meshgrid(y, ydot, indexing="ij")
    phi = invariance_function(Y.ravel(), YD.ravel(), gamma, 2).reshape(Y.shape)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.contourf(
        Y,
        YD,
        (Y > 0).astype(float) + (phi > 0),
        levels=[-0.5, 0.5, 1.5, 2.5],
        colors=["#cfe8ff", "#ffd9b3", "#f4a6a6"],
    )
    boundary = ydot[ydot > 0]
    ax.plot(boundary**2 / (2 * gamma), boundary, "r:", lw=2, label="Φ = 0: y = ẏ²/(2γ)")
    ax.axvline(0.0, color="tab:blue", ls="--", label="constraint y = 0")
    rng = np.random.default_rng(0)
    for start in ([-1.5, 1.9], [-0.6, 1.5], [-1.8, 0.5]):
        state = np.array(start, dtype=float)
        path_y = [state.copy()]
        for _ in range(round(3.0 / dt)):
            z_c = corrective_pseudo_input([state[0]], [state[1]], gamma, 2, dt=dt).z_max[0]
            z = min(rng.uniform(0.0, 4.0), z_c)  # a nominal input that pushes toward y = 0
            state = state + np.array([state[1] * dt + 0.5 * z * dt * dt, z * dt])
            path_y.append(state.copy())
        trace = np.array(path_y)
        ax.plot(trace[:, 0], trace[:, 1], "k-", lw=1)
        ax.plot(*trace[0], "ko", ms=4)
    ax.set(xlabel="y", ylabel="ẏ")
    ax.set_title(
        f"Example 1, γ = {gamma}: invariant (blue), admissible only (orange), violated (red)",
        fontsize=9,
    )
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_integrator_example(
    example: IntegratorExample, runs: dict[tuple[str, str], IntegratorRun], path: Path
) -> None:
    """Fig. 5: state trajectories with V isolines, plus V(t) and h(t)."""
    fig, (ax_x, ax_v, ax_h) = plt.subplots(1, 3, figsize=(15, 4.5))
    x1 = np.linspace(-2, 14, 200)
    x2 = np.linspace(-110, 110, 200)
    X1, X2 = np.meshgrid(x1, x2)
    V = example.lyapunov(np.stack([X1, X2], axis=-1))
    ax_x.contour(X1, X2, V, levels=[500, 1500, 5000, 10000, 20000], colors="0.8", linewidths=0.7)
    ax_x.contour(X1, X2, V, levels=[V_MAX], colors="k", linewidths=1.2)
    ax_x.axvspan(8, 10, color="0.92", label="constraint moves here")
    for variant in VARIANTS:
        run = runs[example.name, variant]
        ax_x.plot(run.x[:, 0], run.x[:, 1], color=COLORS[variant], lw=1, label=LABELS[variant])
        ax_v.plot(run.t, run.V, color=COLORS[variant], lw=1, label=LABELS[variant])
        ax_h.plot(run.t, run.h, color=COLORS[variant], lw=1, label=LABELS[variant])
    ax_x.set(xlabel="x₁", ylabel="x₂", title=f"{example.name}: state trajectories", xlim=(-2, 14))
    ax_v.axhline(V_MAX, color="k", lw=0.8, ls="--", label="V_max")
    ax_v.set(xlabel="t [s]", ylabel="V(x)", yscale="log", title="Lyapunov function")
    ax_h.axhline(0.0, color="k", lw=0.8)
    ax_h.set(
        xlabel="t [s]",
        ylabel="h = 9 + cos 2πt − x₁",
        title="constraint (≤ 0 is safe)",
        ylim=(-12, 11),
    )
    for ax in (ax_x, ax_v, ax_h):
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
