"""Examples 2 and 3 of the paper (Sec. IV-B, Fig. 5) reproduced on the math core.

Run with ``-s`` to print the figures the README quotes.
"""

from __future__ import annotations

import numpy as np
import pytest

from safe_invariance_env.paper.examples import (
    EXAMPLE2,
    EXAMPLE3,
    V_MAX,
    IntegratorRun,
    simulate,
)

DURATION = 60.0


def _summary(run: IntegratorRun) -> str:
    entry = run.entry_index()
    return (
        f"{run.example.name} {run.variant:>10} {run.mode:>7}: "
        f"max h after entry {run.h_between_samples()[entry:].max():+.3e}, "
        f"max V {run.V.max():8.1f}, V over last 10 s [{run.V[-10000:].min():7.1f}, "
        f"{run.V[-10000:].max():7.1f}], max |x2| {np.abs(run.x[:, 1]).max():6.2f}, "
        f"x2(end) {run.x[-1, 1]:+7.2f}"
    )


@pytest.fixture(scope="module")
def runs() -> dict[tuple[str, str, str], IntegratorRun]:
    out = {}
    for example, variant, mode in [
        (EXAMPLE2, "nominal", "sampled"),
        (EXAMPLE2, "invariance", "sampled"),
        (EXAMPLE2, "theorem3", "sampled"),
        (EXAMPLE2, "invariance", "paper"),
        (EXAMPLE3, "invariance", "sampled"),
        (EXAMPLE3, "theorem3", "sampled"),
    ]:
        run = simulate(example, variant, mode=mode, duration=DURATION)
        out[example.name, variant, mode] = run
        print(_summary(run))
    return out


def test_unconstrained_system_violates_the_constraint(runs: dict) -> None:
    """Without invariance control x → 0 and h = 9 + cos 2πt − x₁ becomes positive."""
    run = runs["Example 2", "nominal", "sampled"]
    assert run.h.max() > 5.0
    assert np.linalg.norm(run.x[-1]) < 2.0


@pytest.mark.parametrize("example", ["Example 2", "Example 3"])
@pytest.mark.parametrize("variant", ["invariance", "theorem3"])
def test_sampled_law_keeps_h_nonpositive_at_and_between_samples(
    runs: dict, example: str, variant: str
) -> None:
    """From the first entry on, h ≤ 0 for every t, not only at the samples."""
    run = runs[example, variant, "sampled"]
    entry = run.entry_index()
    assert entry == 0  # x(0) = [11, −85] starts admissible: h(0) = −1
    assert run.h_between_samples()[entry:].max() <= 1e-9
    assert np.all(run.x[:, 0] > 8.0)  # "both constrained trajectories remain at x1 > 8"


def test_paper_law_sampled_at_1khz_overshoots_slightly(runs: dict) -> None:
    """The continuous law (26), run at 1 kHz, lets h go a few mm above 0 (chattering, Rem. 5)."""
    run = runs["Example 2", "invariance", "paper"]
    overshoot = run.h_between_samples().max()
    assert 0.0 < overshoot < 0.05


def test_example2_invariance_alone_lets_x2_grow(runs: dict) -> None:
    """(36) alone: x₂ → ~10 x₁ ≈ 96 and V grows far beyond V_max (Fig. 5a)."""
    run = runs["Example 2", "invariance", "sampled"]
    assert run.x[-1, 1] > 80.0
    assert run.V.max() > 5 * V_MAX


def test_example2_theorem3_bounds_v_and_ends_near_v_max(runs: dict) -> None:
    """Theorem 3: V ≤ max(V_max, V(x(t_inv))) and a limit cycle close to V = V_max."""
    run = runs["Example 2", "theorem3", "sampled"]
    v_inv = run.V[run.entry_index()]
    assert run.V.max() <= max(V_MAX, v_inv) + 1e-9
    late = run.V[-10000:]
    assert late.max() <= V_MAX * 1.001  # only the O(Δt) overshoot of a sampled condition
    assert late.min() >= 0.9 * V_MAX  # stays close to the level set V = V_max
    assert np.abs(run.x[-20000:, 1]).max() < 60.0


def test_example3_theorem3_row_binds_only_while_v_exceeds_v_max(runs: dict) -> None:
    """u_no = −0.1x (Fig. 5b): the constrained trajectories coincide up to a transient.

    V(x(0)) = 7346 > V_max, and while V > V_max Theorem 3's bound is V̇ ≤ V̇_no, which the
    projection (36) exceeds; the row then shifts x₂ (by ≤ 0.54). Once V ≤ V_max the row no
    longer binds and the gap decays at the nominal rate 0.1/s. The paper's figure does not
    resolve this transient; its claim holds exactly from states with V ≤ V_max (next test).
    """
    plain = runs["Example 3", "invariance", "sampled"]
    bounded = runs["Example 3", "theorem3", "sampled"]
    gap = np.abs(plain.x - bounded.x).max(axis=1)
    below = int(np.flatnonzero(bounded.V <= V_MAX)[0])
    print(
        f"Example 3: max gap {gap.max():.3f} until t = {below * plain.dt:.2f} s, "
        f"{gap[-1]:.4f} at t = {DURATION:.0f} s"
    )
    assert gap.max() == pytest.approx(gap[: below + 1].max())  # made while V > V_max
    t = (np.arange(gap.size) - below) * plain.dt
    envelope = gap[below] * np.exp(-0.1 * t[below:]) * 1.01 + 1e-9
    assert np.all(gap[below:] <= envelope)
    assert bounded.V.max() <= bounded.V[0] and plain.V.max() <= plain.V[0]


def test_example3_trajectories_identical_from_inside_v_max() -> None:
    x0 = np.array([11.0, -40.0])  # V(x0) = 1721 < V_max
    plain = simulate(EXAMPLE3, "invariance", duration=20.0, x0=x0)
    bounded = simulate(EXAMPLE3, "theorem3", duration=20.0, x0=x0)
    np.testing.assert_array_equal(plain.x, bounded.x)


def test_paper_command_writes_the_figures(tmp_path, capsys) -> None:
    """`python -m safe_invariance_env.paper` on a short horizon: three PNGs and the table."""
    from safe_invariance_env.paper.__main__ import main

    assert main(["--duration", "1", "--out", str(tmp_path)]) == 0
    for name in ("example1.png", "example2.png", "example3.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    table = capsys.readouterr().out
    assert "Example 2  Theorem 3" in table and "max h (t>=t_inv)" in table
