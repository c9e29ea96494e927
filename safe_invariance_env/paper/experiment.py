"""The paper's experiment (Sec. V, Table I, Figs. 8–9) on the simulated Panda.

Impedance control (7) with K_p = 600 N/m, D_p = 80 Ns/m holds p_des at 1 kHz; a hand
sphere with c_r = 0.4 m protects the end effector (the paper's single constraint (44),
γ = −18 m/s²). Two trials, each shielded and unshielded:

1. **No contact** (Fig. 8): the hand approaches until the sphere would contain p_des by
   0.1 m, stays, and leaves; the end effector must evade and come back.
2. **Pushes** (Fig. 9): the hand hovers 0.02 m outside p_des while a "second human"
   pushes the hand link toward and away from the constraint (measured, as by the JR3
   sensor); forces toward the sphere must not push the end effector into it.

Differences from the paper: p_des = (0.45, 0.133, 0.40) m instead of Table I's
(0.635, 0.133, −0.441) m (a base frame the table-mounted Panda cannot reach); the hand
follows scripted minimum-jerk motions, not a recorded one; pushes act on the Panda's
``hand`` link, a few cm from the end-effector point.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import numpy as np

from safe_invariance_env.evaluation.episodes import Episode, evaluate

P_DES = np.array([0.45, 0.133, 0.40])
RADIUS = 0.4
GAMMA = {"sphere": -18.0}  # Table I

#: Hand waypoints (time s, centre − p_des m) joined by minimum-jerk segments, per trial.
TRIALS: dict[str, dict[str, Any]] = {
    "no_contact": {
        "seconds": 15.0,
        "waypoints": [
            (0.0, 0.70),
            (3.0, 0.70),
            (5.0, 0.30),
            (9.0, 0.30),
            (11.0, 0.70),
            (15.0, 0.70),
        ],
        "pushes": [],
    },
    "pushes": {
        "seconds": 30.0,
        "waypoints": [(0.0, 0.70), (2.0, 0.70), (4.0, 0.42), (30.0, 0.42)],
        # (t0 s, duration s, force N along +x = toward the hand sphere, along +y)
        "pushes": [
            (6.0, 2.0, 30.0, 0.0),
            (10.0, 2.0, -30.0, 0.0),
            (14.0, 3.0, 40.0, 0.0),
            (19.0, 2.0, 0.0, 25.0),
            (23.0, 2.0, -20.0, 0.0),
            (26.0, 3.0, 35.0, 0.0),
        ],
    },
}


def human_csv(waypoints: list[tuple[float, float]], path: Path, rate: float = 100.0) -> Path:
    """Write the hand centre c(t) = p_des + (d(t), 0, 0) sampled at ``rate`` Hz as a CSV."""
    times = np.arange(0.0, waypoints[-1][0] + 1e-9, 1.0 / rate)
    offset = np.empty_like(times)
    for (t0, d0), (t1, d1) in itertools.pairwise(waypoints):
        inside = (times >= t0) & (times <= t1)
        s = (times[inside] - t0) / (t1 - t0)
        offset[inside] = d0 + (d1 - d0) * s**3 * (10 - 15 * s + 6 * s * s)
    centres = P_DES + offset[:, None] * np.array([1.0, 0.0, 0.0])
    rows = np.column_stack([times, centres])
    np.savetxt(path, rows, delimiter=",", header="time,x,y,z", comments="", fmt="%.6f")
    return path


def env_options(trial: str, folder: Path) -> dict[str, Any]:
    spec = TRIALS[trial]
    schedule = [[t0, duration, fx, fy, 0.0] for t0, duration, fx, fy in spec["pushes"]]
    return {
        "frame_skip": 1,
        "episode_seconds": spec["seconds"],
        "initial_joint_noise": 0.0,
        "goal_low": P_DES.tolist(),
        "goal_high": (P_DES + 1e-6).tolist(),
        "protected_points": ["ee"],
        "human": {"radii": [RADIUS], "offsets": [[0.0, 0.0, 0.0]]},
        "human_csv": str(human_csv(spec["waypoints"], folder / f"human_{trial}.csv")),
        "pushes": {"rate": 0.0, "bodies": ["hand"], "measured": True, "schedule": schedule},
    }


def plot_trial(trial: str, runs: dict[bool, Episode], path: Path) -> None:
    """Fig. 8 (no contact) / Fig. 9 (pushes): force toward the sphere, deviation, Φ."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = 3 if trial == "pushes" else 2
    figure, axes = plt.subplots(panels, 1, figsize=(8, 2.4 * panels + 0.6), sharex=True)
    shielded, unshielded = runs[True].trace, runs[False].trace
    t = np.asarray(shielded["time"])
    axis = iter(axes)
    if trial == "pushes":
        ax = next(axis)
        ax.plot(t, shielded["force_toward"], color="tab:orange")
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_ylabel("push toward\nsphere (N)")
    ax = next(axis)
    ax.plot(t, shielded["deviation"], color="tab:red", label="‖p_des − p‖ shielded")
    ax.plot(t, unshielded["deviation"], "--", color="tab:gray", label="‖p_des − p‖ unshielded")
    boundary = np.asarray(shielded["deviation"]) + np.asarray(shielded["clearance"])
    ax.plot(t, boundary, "-.", color="tab:green", label="‖p_des − p‖ + clearance (sphere)")
    ax.set_ylabel("distance (m)")
    ax.legend(fontsize=8, loc="upper right")
    ax = next(axis)
    ax.plot(t, shielded["phi"], color="tab:blue", label="Φ shielded")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_ylabel("Φ (m)")
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=8, loc="lower right")
    figure.suptitle(
        "Fig. 8: no contact, hand approaches" if trial == "no_contact" else "Fig. 9: pushes"
    )
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def run_paper_experiment(folder: Path, workers: int = 2, progress: bool = True) -> list[dict]:
    """Both trials shielded and unshielded; writes ``paper_<trial>.png`` (Figs. 8–9) to
    ``folder`` and returns the result rows, with ``max_deviation`` (m, after 1 s) and, on
    the shielded rows, ``max_phi`` (the largest Φ of the human row)."""
    folder.mkdir(parents=True, exist_ok=True)
    all_rows: list[dict[str, Any]] = []
    for trial in TRIALS:
        rows, grouped = evaluate(
            ["impedance"],
            env_options(trial, folder),
            {"gamma": GAMMA},
            episodes=1,
            workers=workers,
            p_des=P_DES,
            progress=progress,
        )
        runs = {shielded: episodes[0] for (_, shielded), episodes in grouped.items()}
        plot_trial(trial, runs, folder / f"paper_{trial}.png")
        for row in rows:
            row["policy"] = f"impedance ({trial})"
            trace = runs[row["shielded"]].trace
            row["max_deviation"] = float(np.max(trace["deviation"][1000:]))
            if row["shielded"]:
                row["max_phi"] = float(np.nanmax(np.asarray(trace["phi"])))
        all_rows += rows
    return all_rows
