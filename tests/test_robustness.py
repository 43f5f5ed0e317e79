"""``crossloco robustness`` on the CPU with the shipped policy: the nominal run and one perturbation, very short
episodes; the files, a perturbation that measurably changes the run, and one-line errors."""

import json
from pathlib import Path

import numpy as np
from click.testing import CliRunner

from crossloco.cli.main import cli
from crossloco.evaluation.robustness import DESCRIPTIONS
from crossloco.sim.randomization import PERTURBATIONS

SHIPPED = Path(__file__).resolve().parents[1] / "data" / "checkpoints" / "crossloco_synthetic.pt"


def test_push_condition_beside_the_nominal_run(tmp_path):
    out = tmp_path / "rob"
    r = CliRunner().invoke(cli, ["robustness", str(SHIPPED), "--seconds", "0.3", "--condition", "push-1.0",
                                 "--push-interval", "0.1", "--out", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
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
        assert set(row["all"]) == {"episodes", "upright", "completion", "RTR", "ACR"} and row["all"]["episodes"] == 8
        assert row["splits"]
    # two 1 m/s kicks in 0.3 s push the robots off the reference: RTR drops, and the poses differ from nominal
    assert push["all"]["RTR"] < nominal["all"]["RTR"] - 0.05
    a, b = np.load(out / "nominal" / "poses.npz"), np.load(out / "push-1.0" / "poses.npz")
    assert a["p_r"].shape == b["p_r"].shape and not np.allclose(a["p_r"], b["p_r"], atol=1e-3)
    md = (out / "robustness.md").read_text()
    assert "| push-1.0 | base kicked by 1.0 m/s every 0.1 s |" in md and "ΔRTR" in md


def test_bad_input_is_one_line(tmp_path):
    r = CliRunner().invoke(cli, ["robustness", str(tmp_path / "missing.pt")])
    assert r.exit_code != 0 and r.output.strip().startswith("Error:") and len(r.output.strip().splitlines()) == 1
    r = CliRunner().invoke(cli, ["robustness", str(SHIPPED), "--condition", "push-2.0"])
    assert r.exit_code != 0 and "push-2.0" in r.output


def test_every_perturbation_is_described():
    assert list(DESCRIPTIONS) == ["nominal", *PERTURBATIONS]
