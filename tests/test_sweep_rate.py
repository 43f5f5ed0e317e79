"""benchmarks/sweep_rate.py: the summed rate of side-by-side runs over the window in which all of them ran."""

import csv
import os

import numpy as np
import pytest

from benchmarks import sweep_rate
from benchmarks.sweep_rate import iteration_clock, own_mean_rate, summed_rate


def _run(t_end, steps_per_iteration):
    t = np.asarray(t_end, float)
    return t, steps_per_iteration * np.arange(1, len(t) + 1, dtype=float)


def test_two_runs_in_step_sum_their_rates():
    a = _run([1, 2, 3, 4, 5, 6], 100.0)  # 100 steps/s
    b = _run([1, 2, 3, 4, 5, 6], 300.0)  # 300 steps/s
    rate, window = summed_rate([a, b], skip=3)
    assert window == pytest.approx(3.0)  # ends of iteration 3 to 6
    assert rate == pytest.approx(400.0)


def test_a_run_alone_at_the_end_is_not_counted_as_shared():
    # b shares the card until t=6 (both at 100 steps/s), then runs alone at 500 steps/s: summing each run's
    # own mean would count b's solo speed as if shared
    a = _run([1, 2, 3, 4, 5, 6], 100.0)
    t_b = np.array([1, 2, 3, 4, 5, 6, 6.2, 6.4, 6.6, 6.8])
    s_b = np.concatenate([100.0 * np.arange(1, 7), 600 + 100.0 * np.arange(1, 5)])
    rate, window = summed_rate([a, (t_b, s_b)], skip=3)
    assert window == pytest.approx(3.0)
    assert rate == pytest.approx(200.0)
    own_means = 100.0 + np.mean(np.diff(s_b[2:]) / np.diff(t_b[2:]))
    assert own_means > 1.5 * rate  # the old figure, for contrast


def test_runs_that_never_overlap_have_no_window():
    a = _run([1, 2, 3, 4], 100.0)
    b = _run([10, 11, 12, 13], 100.0)
    assert summed_rate([a, b], skip=2) == (0.0, 0.0)
    assert summed_rate([a, _run([1, 2], 100.0)], skip=3) == (0.0, 0.0)  # one run too short


def test_the_clock_comes_from_the_file_and_its_wall_column(tmp_path, capsys):
    for k, (start, rate) in enumerate([(1000.0, 100.0), (1001.5, 200.0)]):
        d = tmp_path / f"run{k + 1}"
        d.mkdir()
        wall = np.arange(1, 9, dtype=float)
        with open(d / "metrics.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["iteration", "env_steps", "wall_s", "steps_per_s"])
            for i, ws in enumerate(wall):
                w.writerow([i + 1, rate * ws, ws, rate])
        os.utime(d / "metrics.csv", (start + wall[-1], start + wall[-1]))
    t, s = iteration_clock(tmp_path / "run2" / "metrics.csv")
    np.testing.assert_allclose(t, 1001.5 + np.arange(1, 9))
    assert own_mean_rate(tmp_path / "run1" / "metrics.csv") == pytest.approx(100.0)
    assert sweep_rate.main(["2x8", str(tmp_path / "run1"), str(tmp_path / "run2"), str(tmp_path / "missing")]) == 0
    out = capsys.readouterr().out
    # window: run2's end of iteration 3 (1004.5) to run1's last end (1008): both at their rates throughout
    assert out.startswith("2x8: 2/3 runs, summed 300 env-steps/s over the 3.5 s all ran")
