"""``crossloco eval --compare`` over seeds, without a simulation: eval folders written by write_report from
constructed evaluations, grouped into methods by repeated --name; the table's means and intervals against NumPy
(t_{0.975,2} = 4.303 from the printed table), the chart's error bars, one method's undefined correct rate, the correct rate left out without poses."""

import json
import math

import matplotlib.axes
import numpy as np
import pytest
from click.testing import CliRunner

from crossloco.cli.eval import _unique
from crossloco.cli.main import cli
from crossloco.evaluation.evaluate import EpisodeResult, Evaluation
from crossloco.evaluation.report import write_report
from crossloco.evaluation.stats import bootstrap_interval


def _seed(method, seed):
    """A fake evaluation: 6 training and 2 held-out clips, some falls, numbers drawn from the seed."""
    rng = np.random.default_rng(seed)
    eps = []
    for k in range(8):
        planned = 100
        steps = int(rng.integers(30, 101)) if k % 3 == 0 else planned
        eps.append(EpisodeResult(f"clip{k}", 0.0, steps, planned, float(rng.uniform(0.5, 1)), float(rng.uniform(0.5, 1)),
                                 steps == planned, 20.0, 0.0, split="held-out" if k >= 6 else "train"))
    div = {s: {"DIV": float(rng.uniform(0.5, 1.5)), "DIV_std": 0.01, "div_subset": 50} for s in ("train", "held-out")}
    factors = {"r2h_factor": float(rng.uniform(0.6, 0.9)), "cycle_factor": float(rng.uniform(0.8, 1.0))}
    return Evaluation("fake", method, eps, float(rng.uniform(0.5, 1.5)), 0.02, 100, 10, totals=factors, div_by_split=div)


def _planned_acr(eps):
    return sum(e.acr_played * e.steps for e in eps) / sum(e.planned_steps for e in eps)


def test_compare_groups_seeds_by_name_with_t_and_bootstrap_intervals(tmp_path, monkeypatch):
    seeds = [_seed("crossloco", s) for s in (1, 2, 3)]
    other = _seed("task-only", 9)
    folders = []
    for k, ev in enumerate([*seeds, other]):
        folders.append(str(tmp_path / f"run{k}"))
        write_report(ev, folders[-1])
    bars = []
    bar = matplotlib.axes.Axes.bar

    def spy(self, x, height, *args, **kw):
        bars.append((kw.get("label"), list(height), kw.get("yerr")))
        return bar(self, x, height, *args, **kw)

    monkeypatch.setattr(matplotlib.axes.Axes, "bar", spy)
    names = ["--name", "CrossLoco"] * 3 + ["--name", "Task-only"]
    r = CliRunner().invoke(cli, ["eval", "--compare", "--judge-steps", "40", *folders, *names, "--out", str(tmp_path / "cmp")])
    assert r.exit_code == 0, r.output
    # these reports hold no poses: the correct rate is left out, and the output names the folders
    note = f"Correct rate: left out, no poses.npz in {', '.join(folders)} (it needs every evaluation's poses)."
    assert note in r.output.splitlines(), r.output
    table = (tmp_path / "cmp" / "compare.md").read_text().splitlines()
    assert table[-1] == note and "correct rate*" not in table[0]
    body = [line for line in table[2:] if line.startswith("| ")]
    assert [line.split(" | ")[:3] for line in body[:4]] == [["| CrossLoco", "train", "3"], ["| CrossLoco", "held-out", "3"],
                                                            ["| Task-only", "train", "1"], ["| Task-only", "held-out", "1"]]
    rows = json.loads((tmp_path / "cmp" / "compare.json").read_text())["methods"]
    assert [(row["method"], row["seeds"]) for row in rows] == [("CrossLoco", 3), ("Task-only", 1)]
    for split in ("train", "held-out"):
        per_seed = np.array([_planned_acr([e for e in ev.episodes if e.split == split]) for ev in seeds])
        cell = rows[0]["splits"][split]["ACR"]
        half = 4.303 * per_seed.std(ddof=1) / math.sqrt(3)
        assert cell["mean"] == pytest.approx(per_seed.mean())
        lo, hi = cell["ci95"]
        assert (lo + hi) / 2 == pytest.approx(per_seed.mean()) and (hi - lo) / 2 == pytest.approx(half, rel=2e-4)
        boot = bootstrap_interval([[e for e in ev.episodes if e.split == split] for ev in seeds])
        assert cell["bootstrap95"] == pytest.approx(list(boot))
        div = np.array([ev.div_by_split[split]["DIV"] for ev in seeds])
        assert rows[0]["splits"][split]["DIV"]["mean"] == pytest.approx(div.mean())
        lo, hi = rows[0]["splits"][split]["DIV"]["ci95"]
        assert (hi - lo) / 2 == pytest.approx(4.303 * div.std(ddof=1) / math.sqrt(3), rel=2e-4)
        assert rows[1]["splits"][split]["ACR"]["ci95"] is None  # one seed: no interval over seeds
    assert rows[0]["splits"]["all"]["ACR"]["mean"] == pytest.approx(np.mean([_planned_acr(ev.episodes) for ev in seeds]))
    # r_cpd's two factors (over all clips) per method: their mean and t interval over seeds, in the json and the table
    for key, label in (("r2h_factor", "exp(-e_r2h)"), ("cycle_factor", "exp(-e_cycle)")):
        per_seed = np.array([ev.totals[key] for ev in seeds])
        cell = rows[0]["extras"][key]
        assert cell["mean"] == pytest.approx(per_seed.mean())
        assert (cell["ci95"][1] - cell["ci95"][0]) / 2 == pytest.approx(4.303 * per_seed.std(ddof=1) / math.sqrt(3), rel=2e-4)
        assert rows[1]["extras"][key]["ci95"] is None and rows[1]["extras"][key]["mean"] == pytest.approx(other.totals[key])
    cells = lambda line: [x.strip() for x in line.strip("|").split("|")]  # noqa: E731
    at = next(k for k, line in enumerate(table) if "exp(-e_r2h)" in line)
    head, first = cells(table[at]), cells(table[at + 2])  # the header, then the first method's row
    c = rows[0]["extras"]["cycle_factor"]
    assert first[0] == "CrossLoco" and first[head.index("exp(-e_cycle)")] == f"{c['mean']:.3f} ± {c['ci95'][1] - c['mean']:.3f}"
    # the table's cell: mean ± t half width [bootstrap]
    c = rows[0]["splits"]["train"]["ACR"]
    assert f"| {c['mean']:.3f} ± {c['ci95'][1] - c['mean']:.3f} [{c['bootstrap95'][0]:.3f}, {c['bootstrap95'][1]:.3f}] |" in body[0]
    # the chart (panels ACR, DIV, RTR; in each one bar per method and split): the error bar is the t interval
    # (several seeds) or the bootstrap interval (one seed)
    label, heights, ((lo0, lo1), (hi0, hi1)) = bars[0]
    assert label == "train" and heights[0] == pytest.approx(c["mean"]) and len(bars) == 6
    assert (lo0, hi0) == pytest.approx((c["mean"] - c["ci95"][0], c["ci95"][1] - c["mean"]))
    single = rows[1]["splits"]["train"]["ACR"]
    assert (lo1, hi1) == pytest.approx((single["mean"] - single["bootstrap95"][0], single["bootstrap95"][1] - single["mean"]))
    assert (tmp_path / "cmp" / "compare.png").stat().st_size > 1000
    # one method (three seeds): no other methods to train its correct-rate judge on
    r = CliRunner().invoke(cli, ["eval", "--compare", "--judge-steps", "40", *folders[:3], "--out", str(tmp_path / "one")])
    assert r.exit_code == 0 and "undefined with one method" in r.output, r.output
    assert json.loads((tmp_path / "one" / "compare.json").read_text())["methods"][0]["seeds"] == 3  # named by the runs


def test_repeated_names_get_their_own_folders():
    taken = set()
    assert [_unique(n, taken) for n in ("CrossLoco", "CrossLoco", "Task-only", "CrossLoco")] == [
        "CrossLoco", "CrossLoco-2", "Task-only", "CrossLoco-3"]


def test_baseline_sets_each_method_against_it_episode_by_episode(tmp_path):
    """--baseline: episodes matched by clip and start, each method's value the mean over its seeds; the mean
    difference and the share of episodes where the method is higher against NumPy, per split; the bootstrap interval
    holds the mean difference; a method set against itself differs by exactly 0; a wrong name is one line, before
    any table is written."""
    seeds = [_seed("crossloco", s) for s in (1, 2)]
    base = _seed("r2h-only", 7)
    folders = []
    for k, ev in enumerate([*seeds, base]):
        folders.append(str(tmp_path / f"run{k}"))
        write_report(ev, folders[-1])
    names = ["--name", "CrossLoco", "--name", "CrossLoco", "--name", "R2H-only"]
    r = CliRunner().invoke(cli, ["eval", "--compare", "--judge-steps", "40", *folders, *names, "--baseline", "R2H-only", "--out", str(tmp_path / "cmp")])
    assert r.exit_code == 0, r.output
    paired = json.loads((tmp_path / "cmp" / "compare.json").read_text())["paired"]
    assert [(row["method"], row["baseline"]) for row in paired] == [("CrossLoco", "R2H-only")]
    for split in ("all", "train", "held-out"):
        keep = [k for k, e in enumerate(base.episodes) if split == "all" or e.split == split]
        for key in ("acr", "rtr"):
            mine = np.mean([[getattr(ev.episodes[k], key) for k in keep] for ev in seeds], axis=0)
            d = mine - np.array([getattr(base.episodes[k], key) for k in keep])
            cell = paired[0]["splits"][split][key.upper()]
            assert paired[0]["splits"][split]["episodes"] == len(keep)
            assert cell["mean_diff"] == pytest.approx(d.mean(), rel=1e-9)
            assert cell["share_higher"] == pytest.approx((d > 0).mean())
            lo, hi = cell["bootstrap95"]
            assert lo <= d.mean() <= hi and lo < hi
    table = (tmp_path / "cmp" / "compare.md").read_text()
    c = paired[0]["splits"]["held-out"]["ACR"]
    assert f"| CrossLoco | held-out | 2 | {c['mean_diff']:+.3f} [{c['bootstrap95'][0]:+.3f}, {c['bootstrap95'][1]:+.3f}] |" in table
    # the same runs under two names: every difference is exactly 0, no episode higher
    r = CliRunner().invoke(cli, ["eval", "--compare", "--judge-steps", "40", folders[0], folders[0], "--name", "a", "--name", "b",
                                 "--baseline", "a", "--out", str(tmp_path / "self")])
    assert r.exit_code == 0, r.output
    cell = json.loads((tmp_path / "self" / "compare.json").read_text())["paired"][0]["splits"]["all"]["ACR"]
    assert cell == {"mean_diff": 0.0, "share_higher": 0.0, "bootstrap95": [0.0, 0.0]}
    r = CliRunner().invoke(cli, ["eval", "--compare", "--judge-steps", "40", *folders, *names, "--baseline", "Task-only", "--out", str(tmp_path / "bad")])
    assert r.exit_code != 0 and "'Task-only' is none of the --name values (CrossLoco, R2H-only)" in r.output
    assert not (tmp_path / "bad").exists()
    # a clip held out by one method and trained on by the other: refused, not mixed into one split's row
    other = _seed("task-only", 8)
    other.episodes[0].split = "held-out"
    write_report(other, tmp_path / "other")
    r = CliRunner().invoke(cli, ["eval", "--compare", "--judge-steps", "40", folders[2], str(tmp_path / "other"), "--name", "R2H-only",
                                 "--name", "Task-only", "--baseline", "R2H-only", "--out", str(tmp_path / "apart")])
    assert r.exit_code != 0 and "'Task-only' and the baseline 'R2H-only' split the clips differently (clip0)" in r.output
    assert not (tmp_path / "apart").exists()
    r = CliRunner().invoke(cli, ["eval", folders[0], "--baseline", "x"])
    assert r.exit_code != 0 and "--baseline needs --compare" in r.output


def test_metrics_md_says_which_episodes_repeat_a_start(tmp_path):
    """Episodes of a clip that start where an earlier one did (the clip too short for several starts) are counted and
    their clips named in metrics.md; a report without any has no such line."""
    from crossloco.evaluation.report import repeated_starts

    ev = _seed("crossloco", 1)
    assert repeated_starts(ev.episodes) == (0, [])
    write_report(ev, tmp_path / "distinct")
    assert "start where another" not in (tmp_path / "distinct" / "metrics.md").read_text()
    ev.episodes[1].clip = ev.episodes[2].clip = ev.episodes[3].clip = "clip0"  # all start at 0 s, as clip0's first
    assert repeated_starts(ev.episodes) == (3, ["clip0"])
    write_report(ev, tmp_path / "short")
    assert ("3 episodes start where another of the same clip does (clip0: too short for several starts)"
            in (tmp_path / "short" / "metrics.md").read_text())


def test_the_paired_differences_resample_clips():
    """--baseline's interval resamples clips: the matched episodes of a clip (several starts) move together, so with
    the differences equal within each clip it is the bootstrap over the clips' differences (NumPy reference, the
    clips' sums over their counts), not the narrower one over the episodes drawn one by one."""
    from crossloco.evaluation.compare import paired_rows

    def ev(method, acr):
        eps = [EpisodeResult(c, s, 100, 100, acr[c] + 0.01 * s, 0.5, True, 20.0, 0.0, split="held-out")
               for c in acr for s in ((0.0, 2.0, 4.0) if c != "short" else (0.0,))]
        return Evaluation("fake", method, eps, 1.0, 0.02, 100, 10)

    base = ev("base", {"walk": 0.5, "run": 0.6, "turn": 0.4, "jump": 0.7, "short": 0.5})
    mine = ev("mine", {"walk": 0.9, "run": 0.5, "turn": 0.7, "jump": 0.6, "short": 0.8})
    cell = paired_rows([mine, base], "base", resamples=1000, seed=3)[0]["splits"]["held-out"]["ACR"]
    d = {"jump": -0.1, "run": -0.1, "short": 0.3, "turn": 0.3, "walk": 0.4}  # clips in sorted order
    n = np.array([3.0, 3.0, 1.0, 3.0, 3.0])
    s = np.array(list(d.values())) * n
    idx = np.random.default_rng(3).integers(0, 5, size=(1000, 5))
    ref = np.percentile(s[idx].sum(1) / n[idx].sum(1), [2.5, 97.5])
    assert cell["mean_diff"] == pytest.approx(s.sum() / n.sum())
    assert cell["bootstrap95"] == pytest.approx(list(ref), abs=1e-9)
    per_episode = np.repeat(list(d.values()), n.astype(int))
    idx = np.random.default_rng(3).integers(0, 13, size=(1000, 13))
    lo, hi = np.percentile(per_episode[idx].mean(1), [2.5, 97.5])
    assert hi - lo < 0.8 * (cell["bootstrap95"][1] - cell["bootstrap95"][0])
