"""The shield-time histogram (``wrappers.latency``): percentiles to one bin, merging,
pickling, the compiled twin of its binning, and what evaluate and training report."""

from __future__ import annotations

import pickle
from collections import namedtuple

import numpy as np
import pytest

from safe_invariance_env.errors import InvalidInputError
from safe_invariance_env.wrappers import latency as lat
from safe_invariance_env.wrappers.loop_layout import SR


def _histogram(seconds) -> lat.LatencyHistogram:
    histogram = lat.LatencyHistogram()
    for value in seconds:
        histogram.record(float(value))
    return histogram


def test_percentiles_are_known_to_one_bin_and_the_maximum_exactly() -> None:
    rng = np.random.default_rng(0)
    for sigma in (0.1, 1.0, 3.0):
        seconds = np.exp(rng.normal(np.log(20e-6), sigma, size=5001))
        histogram = _histogram(seconds)
        ranked = np.sort(seconds)
        for q in (1.0, 50.0, 90.0, 99.0, 99.9, 100.0):
            true = ranked[int(np.ceil(q / 100 * seconds.size)) - 1]  # nearest rank
            reported = histogram.percentile(q)
            if true < lat.FLOOR:  # below the first bin's lower edge: only its upper one
                assert reported <= lat.upper_edge(0)
                continue
            assert true <= reported <= true * (1.0 + lat.RESOLUTION) * (1 + 1e-12), (sigma, q)
        assert histogram.summary()["max_us"] == 1e6 * seconds.max()
        assert histogram.samples == seconds.size


def test_times_outside_the_bins_are_counted_at_the_ends() -> None:
    histogram = _histogram([0.0, 1e-9, float("nan"), 100.0])
    assert histogram.counts[0] == 3 and histogram.counts[-1] == 1
    assert lat.bin_of(lat.FLOOR * 10 ** (1 / lat.PER_DECADE) * 1.0001) == 1
    assert np.isnan(lat.LatencyHistogram().percentile(50.0))
    assert np.isnan(lat.LatencyHistogram().summary()["max_us"])
    for q in (0.0, -1.0, 101.0):
        with pytest.raises(InvalidInputError, match="expected 0 < q <= 100"):
            histogram.percentile(q)


def test_histograms_merge_as_their_samples_concatenate_and_pickle() -> None:
    rng = np.random.default_rng(1)
    parts = [np.exp(rng.normal(np.log(1e-5), 1.0, size=n)) for n in (10, 300, 1)]
    total = lat.merged([_histogram(part) for part in parts] + [None])
    whole = _histogram(np.concatenate(parts))
    np.testing.assert_array_equal(total.counts, whole.counts)
    assert total.summary() == whole.summary()
    copied = pickle.loads(pickle.dumps(whole))
    np.testing.assert_array_equal(copied.counts, whole.counts)
    assert copied.summary() == whole.summary()
    twin = whole.copy()
    twin.clear()
    assert twin.samples == 0 and whole.samples == 311


def test_the_compiled_twin_bins_as_the_reference() -> None:
    pytest.importorskip("numba")
    from safe_invariance_env.wrappers.shield_loop_kernels import record_shield_time

    Arrays = namedtuple("Arrays", "reals latency latency_max")
    arrays = Arrays(np.zeros(len(SR)), np.zeros(lat.BINS, dtype=np.int64), np.zeros(1))
    edges = [lat.upper_edge(i) for i in range(0, lat.BINS, 7)]
    rng = np.random.default_rng(2)
    seconds = [0.0, 1e-12, 100.0, *edges, *(np.nextafter(e, 0.0) for e in edges)]
    seconds += list(np.exp(rng.uniform(np.log(1e-8), np.log(20.0), size=2000)))
    for value in seconds:
        record_shield_time(arrays, value)
    reference = _histogram(seconds)
    np.testing.assert_array_equal(arrays.latency, reference.counts)
    assert arrays.latency_max[0] == reference.largest[0]
    assert arrays.reals[SR.last_time] == seconds[-1]
    assert arrays.reals[SR.solve_time] == pytest.approx(sum(seconds))


def test_evaluate_and_the_shield_report_the_tail_of_every_physics_step(tmp_path) -> None:
    import gymnasium as gym

    from safe_invariance_env import InvarianceShield
    from safe_invariance_env.evaluation import Job, run_job, shield_latency

    env = InvarianceShield(gym.make("SafeInvariance/PandaHuman-v1"), backend="numpy")
    env.reset(seed=0)
    for _ in range(3):
        env.step(env.action_space.sample())
    frames = round(env.unwrapped.time / env.unwrapped.model.opt.timestep)
    assert env.latency.samples == frames > 0
    env.latency.clear()
    assert env.latency.samples == 0
    env.close()
    options = {"episode_seconds": 0.1}
    shielded = run_job(Job("zero", True, options, {"backend": "numpy"}, (0, 1)))
    unshielded = run_job(Job("zero", False, options, {}, (0,)))
    assert [e.latency.samples for e in shielded] == [e.safety["physics_steps"] for e in shielded]
    assert unshielded[0].latency is None and shield_latency(unshielded) is None
    summary = shield_latency(shielded)
    assert summary["samples"] == sum(e.safety["physics_steps"] for e in shielded)
    assert 0.0 < summary["p50_us"] <= summary["p99_us"] <= summary["max_us"]
