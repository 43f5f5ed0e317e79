"""``crossloco robustness`` on the CPU with the shipped policy: the nominal run and one perturbation, very short
episodes; the files, a perturbation that measurably changes the run, and one-line errors."""

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from crossloco.cli.main import cli
from crossloco.evaluation.robustness import DESCRIPTIONS, load_report
from crossloco.sim.randomization import PERTURBATIONS

SHIPPED = Path(__file__).resolve().parents[1] / "data" / "checkpoints" / "crossloco_synthetic.pt"


@pytest.fixture(scope="module")
def pushed(tmp_path_factory):
    """The shipped policy, nominal and pushed, very short episodes: (folder, CLI output)."""
    out = tmp_path_factory.mktemp("robustness") / "rob"
    r = CliRunner().invoke(cli, ["robustness", str(SHIPPED), "--seconds", "0.3", "--condition", "push-1.0",
                                 "--push-interval", "0.1", "--out", str(out), "--quiet", "--no-sim2sim"])
    assert r.exit_code == 0, r.output
    return out, r


def test_push_condition_beside_the_nominal_run(pushed):
    out, r = pushed
    assert "[1/2] nominal" in r.output and "[2/2] push-1.0" in r.output
    for f in ("robustness.md", "robustness.json", "nominal/metrics.json", "nominal/per_clip.csv",
              "push-1.0/metrics.json", "push-1.0/poses.npz"):
        assert (out / f).is_file(), f
    report = json.loads((out / "robustness.json").read_text())
    nominal, push = report["conditions"]
    assert (nominal["name"], push["name"]) == ("nominal", "push-1.0")
    assert push["overrides"]["env__randomization__push_velocity"] == [1.0, 1.0]
    assert nominal["overrides"] == {"env__randomization__enabled": False}
    for row in (nominal, push):
        assert set(row["all"]) == {"episodes", "upright", "completion", "RTR", "ACR", "pushed", "upright_pushed"}
        assert row["all"]["episodes"] == 8 and row["splits"]
    # the schedule: 15 steps of 20 ms, a push due every 5 steps from step 5 on, so every played-out episode gets two
    for condition, pushes in (("nominal", 0), ("push-1.0", 2)):
        for e in csv.DictReader(open(out / condition / "per_clip.csv")):
            if int(e["steps"]) == 15:
                assert int(e["pushes"]) == pushes, (condition, e)
    assert (nominal["all"]["pushed"], nominal["all"]["upright_pushed"]) == (0, None)
    assert push["all"]["pushed"] == 8 and push["all"]["upright_pushed"] == pytest.approx(push["all"]["upright"])
    # two 1 m/s kicks in 0.3 s push the robots off the reference: RTR drops, and the poses differ from nominal
    assert push["all"]["RTR"] < nominal["all"]["RTR"] - 0.05
    a, b = np.load(out / "nominal" / "poses.npz"), np.load(out / "push-1.0" / "poses.npz")
    assert a["p_r"].shape == b["p_r"].shape and not np.allclose(a["p_r"], b["p_r"], atol=1e-3)
    md = (out / "robustness.md").read_text()
    assert "| push-1.0 | base kicked by 1.0 m/s every 0.1 s |" in md and "ΔRTR" in md


def test_the_c_mujoco_row_is_sim2sims_own_report(pushed, tmp_path):
    """By default (mujoco and onnxruntime installed) the nominal episodes also play in C MuJoCo into OUT/sim2sim, and
    the table's "sim2sim" row holds the figures `crossloco sim2sim` itself gives for the same clips and starts."""
    pytest.importorskip("mujoco")
    pytest.importorskip("onnxruntime")
    out = tmp_path / "rob"
    args = ["--seconds", "0.3", "--episodes", "2", "--quiet"]
    r = CliRunner().invoke(cli, ["robustness", str(SHIPPED), *args, "--condition", "friction-1.2", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert (out / "sim2sim" / "sim2sim.json").is_file() and not (pushed[0] / "sim2sim").exists()
    r = CliRunner().invoke(cli, ["sim2sim", str(SHIPPED), *args, "--out", str(tmp_path / "alone")])
    assert r.exit_code == 0, r.output
    alone = json.loads((tmp_path / "alone" / "metrics.json").read_text())["summary"]
    row = next(line for line in (out / "robustness.md").read_text().splitlines() if line.startswith("| sim2sim |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert alone["episodes"] == 16
    assert cells[2] == f"{alone['upright']:.0%}" and cells[3] == "–"  # no pushes in C MuJoCo
    assert cells[5] == f"{alone['RTR']:.3f}" and cells[7] == f"{alone['ACR']:.3f}"
    assert list(json.loads((out / "robustness.json").read_text())["conditions"][k]["name"] for k in (0, 1)) == [
        "nominal", "friction-1.2"]  # the json keeps Newton's conditions; the row is read from sim2sim/
    nominal, mujoco_row = load_report(out)["conditions"][:2]
    assert mujoco_row["all"]["RTR"] == pytest.approx(alone["RTR"], abs=1e-12)
    assert mujoco_row["all"]["RTR"] != pytest.approx(nominal["all"]["RTR"], abs=1e-6)  # another simulator, not a copy


def test_without_the_sim2sim_packages_the_row_is_refused_or_left_out(monkeypatch, tmp_path):
    """A package sim-to-sim needs is missing (a name that is no package): --sim2sim refuses in one line before any
    evaluation; by default the table comes without the C MuJoCo row, and says so."""
    import crossloco.export.sim2sim as s2s

    monkeypatch.setattr(s2s, "SIM2SIM_PACKAGES", ("onnx", "no_such_package_crossloco"))
    r = CliRunner().invoke(cli, ["robustness", str(SHIPPED), "--sim2sim", "--out", str(tmp_path / "a")])
    assert r.exit_code == 1 and "no_such_package_crossloco" in r.output and "crossloco[sim2sim]" in r.output
    assert len(r.output.strip().splitlines()) == 1 and not (tmp_path / "a").exists()
    r = CliRunner().invoke(cli, ["robustness", str(SHIPPED), "--seconds", "0.1", "--condition", "friction-1.2",
                                 "--out", str(tmp_path / "b"), "-q"])
    assert r.exit_code == 0, r.output
    assert "note: no C MuJoCo row" in r.output and not (tmp_path / "b" / "sim2sim").exists()
    assert "| sim2sim |" not in (tmp_path / "b" / "robustness.md").read_text()


def test_bad_input_is_one_line(tmp_path):
    r = CliRunner().invoke(cli, ["robustness", str(tmp_path / "missing.pt")])
    assert r.exit_code != 0 and r.output.strip().startswith("Error:") and len(r.output.strip().splitlines()) == 1
    r = CliRunner().invoke(cli, ["robustness", str(SHIPPED), "--condition", "push-2.0"])
    assert r.exit_code != 0 and "push-2.0" in r.output


def test_every_perturbation_is_described():
    assert list(DESCRIPTIONS) == ["nominal", *PERTURBATIONS]


def test_compare_pools_seeds_into_t_intervals_and_adds_the_sim2sim_row(pushed, tmp_path):
    """Three robustness folders, two seeds of method A and one of B; A's first seed has a sim2sim report (here the
    nominal eval's own folder, the same format). Reference: NumPy means and t_{0.975,1} = 12.706 s / sqrt(2)."""
    src, _ = pushed
    a1, a2, b1 = tmp_path / "a1", tmp_path / "a2", tmp_path / "b1"
    shutil.copytree(src, a1)
    shutil.copytree(src / "nominal", a1 / "sim2sim")
    report = json.loads((src / "robustness.json").read_text())
    for folder, shift in ((a2, -0.25), (b1, -0.5)):
        folder.mkdir()
        changed = json.loads(json.dumps(report))
        for row in changed["conditions"][1:]:  # the pushed row only: ΔRTR changes by the shift
            for part in (row["all"], *row["splits"].values()):
                part["RTR"] += shift
                part["upright"] = max(0.0, part["upright"] + shift)
        (folder / "robustness.json").write_text(json.dumps(changed))
    out = tmp_path / "cmp"
    r = CliRunner().invoke(cli, ["robustness", "--compare", str(a1), str(a2), str(b1), "--name", "A", "--name", "A",
                                 "--name", "B", "--out", str(out)])
    assert r.exit_code == 0, r.output
    got = json.loads((out / "robustness_compare.json").read_text())
    assert got["methods"] == {"A": 2, "B": 1}
    rows = {c["condition"]: c for c in got["conditions"]}
    assert list(rows) == ["nominal", "sim2sim", "push-1.0"]
    split = got["splits"][0]
    nominal = report["conditions"][0]["splits"][split]
    push = report["conditions"][1]["splits"][split]
    deltas = np.array([push["RTR"] - nominal["RTR"], push["RTR"] - 0.25 - nominal["RTR"]])
    cell = rows["push-1.0"]["methods"]["A"][split]["ΔRTR"]
    assert cell["seeds"] == 2 and cell["mean"] == pytest.approx(deltas.mean())
    half = 12.706205 * deltas.std(ddof=1) / np.sqrt(2)
    assert cell["ci95"] == pytest.approx([deltas.mean() - half, deltas.mean() + half], rel=1e-5)
    b = rows["push-1.0"]["methods"]["B"][split]
    assert b["RTR"]["mean"] == pytest.approx(push["RTR"] - 0.5) and b["RTR"]["ci95"] is None  # one seed
    s2s = rows["sim2sim"]["methods"]["A"][split]
    assert s2s["RTR"]["seeds"] == 1 and s2s["RTR"]["mean"] == pytest.approx(nominal["RTR"], rel=1e-6)
    assert rows["sim2sim"]["methods"]["B"][split]["RTR"]["mean"] is None  # B has no sim2sim report
    md = (out / "robustness_compare.md").read_text()
    assert "| A: upright | ACR | ΔACR | RTR | ΔRTR | B: upright" in md and "| sim2sim |" in md
    # a folder that is not a robustness report, and sources without --compare: one line each
    r = CliRunner().invoke(cli, ["robustness", "--compare", str(tmp_path / "cmp"), "--out", str(tmp_path / "x")])
    assert r.exit_code != 0 and len(r.output.strip().splitlines()) == 1, r.output
    r = CliRunner().invoke(cli, ["robustness", str(a1), str(a2)])
    assert r.exit_code != 0 and "--compare" in r.output


def test_push_draws_pool_the_same_episodes_under_other_push_directions(pushed, tmp_path):
    """--push-draws 2 plays the push condition with the directions of seeds 0 and 1, each in its own folder: the
    seed-0 draw is the single run of the fixture (same seed, clips and starts), the seed-1 draw pushes otherwise,
    and the row holds the episodes of both with figures pooled over them (reference: the two reports' own summaries,
    averaged with NumPy, since every draw has the same episodes and planned steps)."""
    single, _ = pushed
    out = tmp_path / "draws"
    r = CliRunner().invoke(cli, ["robustness", str(SHIPPED), "--seconds", "0.3", "--condition", "push-1.0",
                                 "--push-interval", "0.1", "--push-draws", "2", "--out", str(out), "--quiet",
                                 "--no-sim2sim"])
    assert r.exit_code == 0, r.output
    assert "draw 1/2: push directions from seed 0" in r.output and "draw 2/2: push directions from seed 1" in r.output
    assert not (out / "push-1.0" / "metrics.json").exists()
    summaries = [json.loads((out / "push-1.0" / f"seed-{s}" / "metrics.json").read_text())["summary"] for s in (0, 1)]
    alone = json.loads((single / "push-1.0" / "metrics.json").read_text())["summary"]
    assert summaries[0]["RTR"] == pytest.approx(alone["RTR"], abs=1e-9)  # draw 0 is the plain run
    assert summaries[1]["RTR"] != pytest.approx(alone["RTR"], abs=1e-6)  # other directions, other episodes
    nominal = json.loads((single / "nominal" / "metrics.json").read_text())["summary"]
    assert json.loads((out / "nominal" / "metrics.json").read_text())["summary"]["RTR"] == pytest.approx(nominal["RTR"])
    report = json.loads((out / "robustness.json").read_text())
    assert report["push_draws"] == 2
    row = report["conditions"][1]
    assert row["name"] == "push-1.0" and row["folder"] == "push-1.0" and len(row["draws"]) == 2
    assert [d["seed"] for d in row["draws"]] == [0, 1] and row["draws"][1]["folder"] == "push-1.0/seed-1"
    assert row["all"]["episodes"] == 16 and report["conditions"][0]["all"]["episodes"] == 8
    for k in ("upright", "completion", "RTR", "ACR"):
        assert row["all"][k] == pytest.approx(np.mean([s[k] for s in summaries]), abs=1e-12), k
    clips = [r for s in (0, 1) for r in csv.DictReader(open(out / "push-1.0" / f"seed-{s}" / "per_clip.csv"))]
    planned = np.array([int(c["planned_steps"]) for c in clips])  # RTR over the planned steps of all 16 episodes
    assert row["all"]["RTR"] == pytest.approx((np.array([float(c["rtr"]) for c in clips]) * planned).sum() / planned.sum(),
                                              abs=1e-4)  # per_clip.csv rounds to 5 digits
    for split, part in row["splits"].items():
        assert part["RTR"] == pytest.approx(np.mean([s["splits"][split]["RTR"] for s in summaries]), abs=1e-12)
        assert part["episodes"] == sum(s["splits"][split]["episodes"] for s in summaries)
    md = (out / "robustness.md").read_text()
    assert "over 2 draws of the push directions (seeds 0-1" in md
    assert "| push-1.0 | base kicked by 1.0 m/s every 0.1 s, 2 draws of the directions |" in md
    assert load_report(out)["conditions"][1]["all"]["episodes"] == 16  # --compare reads the pooled row


def test_the_push_rows_count_the_episodes_no_push_reached():
    """An episode shorter than the push interval receives no push: its upright counts in the push row, and the
    upright rate over the pushed episodes leaves it out (reference: counted by hand). Reports and episodes from
    before the pushes were counted show no such figure."""
    from crossloco.evaluation.evaluate import Evaluation, EpisodeResult
    from crossloco.evaluation.robustness import compare_rows, compare_table, table

    def ep(clip, upright, pushes):
        return EpisodeResult(clip, 0.0, 50, 50, 0.5, 0.5, upright, 20.0, 0.0, split="held-out", pushes=pushes)

    pushed = [ep("long", True, 3), ep("long", False, 1), ep("long", True, 2), ep("short", True, 0)]
    summary = Evaluation("x", "y", pushed, 0, 0, 1, 1).summary()
    assert summary["upright"] == 0.75 and (summary["pushed"], summary["upright_pushed"]) == (3, pytest.approx(2 / 3))
    assert summary["splits"]["held-out"]["pushed"] == 3
    nominal = Evaluation("x", "y", [ep("long", True, 0)] * 3 + [ep("short", True, 0)], 0, 0, 1, 1).summary()
    assert (nominal["pushed"], nominal["upright_pushed"]) == (0, None)
    old = Evaluation("x", "y", [ep("long", True, None)], 0, 0, 1, 1).summary()
    assert (old["pushed"], old["upright_pushed"]) == (None, None)

    def row(name, s):
        part = {k: s[k] for k in ("episodes", "upright", "completion", "RTR", "ACR", "pushed", "upright_pushed")}
        return {"name": name, "description": name, "all": part, "splits": {"held-out": part}}

    report = {"policy": "p", "motions": "m", "episodes": 1, "seconds": None, "seed": 0,
              "conditions": [row("nominal", nominal), row("push-1.0", summary)]}
    md = table(report).splitlines()
    assert md[-1].startswith("| push-1.0 | push-1.0 | 75% | 67% of 3 |") and md[-2].startswith("| nominal | nominal | 100% | – |")
    compared = compare_rows([("A", report), ("A", report)])
    cell = compared["conditions"][1]["methods"]["A"]["held-out"]
    assert cell["pushed"] == 6 and cell["episodes"] == 8 and cell["upright_pushed"]["mean"] == pytest.approx(2 / 3)
    assert "| push-1.0 | 67% ± 0% (6 of 8) |" in compare_table(compared)
    older = json.loads(json.dumps(report))
    for r in older["conditions"]:
        for k in ("pushed", "upright_pushed"):
            del r["all"][k], r["splits"]["held-out"][k]
    assert "| push-1.0 | push-1.0 | 75% | – |" in table(older)
    unreached = json.loads(json.dumps(report))  # every clip shorter than the interval: no push reached any episode
    for part in (unreached["conditions"][1]["all"], unreached["conditions"][1]["splits"]["held-out"]):
        part.update(pushed=0, upright_pushed=None)
    assert "| push-1.0 | push-1.0 | 75% | none of 4 |" in table(unreached)
    assert "Over the episodes that at least one push reached" not in compare_table(compare_rows([("A", older)]))
