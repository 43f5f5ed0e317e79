"""``crossloco export policy``: TorchScript / ONNX exports of the shipped checkpoint equal act_inference,
take any batch size, carry a JSON that describes the observation exactly, and fail cleanly."""

import json
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from crossloco.cli.main import cli

REPO = Path(__file__).resolve().parent.parent
CHECKPOINT = REPO / "data" / "checkpoints" / "crossloco_synthetic.pt"


def _export(out: Path, *extra: str):
    return CliRunner().invoke(cli, ["export", "policy", str(CHECKPOINT), "--out", str(out), *extra])


@pytest.fixture(scope="module")
def policy():
    from crossloco.learn.checkpoint import load_policy

    return load_policy(CHECKPOINT)[1]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Both formats exported once through the CLI: {format: path} (onnx only when `onnx` is installed)."""
    d = tmp_path_factory.mktemp("export")
    out = {}
    r = _export(d / "policy.pt")
    assert r.exit_code == 0, r.output
    assert "wrote" in r.output and "policy.pt.json" in r.output
    out["torchscript"] = d / "policy.pt"
    try:
        import onnx  # noqa: F401

        r = _export(d / "policy.onnx")
        assert r.exit_code == 0, r.output
        out["onnx"] = d / "policy.onnx"
    except ImportError:
        pass
    return out


def _runner(fmt, path):
    if fmt == "torchscript":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = torch.jit.load(str(path)).eval()
        return lambda x: m(torch.from_numpy(x)).detach().numpy()
    ort = pytest.importorskip("onnxruntime", reason="onnxruntime not installed (pip install -e '.[test]'): ONNX not run")
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == ["obs"] and [o.name for o in sess.get_outputs()] == ["actions"]
    return lambda x: sess.run(["actions"], {"obs": x})[0]


@pytest.fixture(params=["torchscript", "onnx"])
def run(request, exported):
    if request.param not in exported:
        pytest.skip("onnx not installed (pip install -e '.[export]'): ONNX export not tested")
    return _runner(request.param, exported[request.param])


def _obs(policy, n, seed):
    g = torch.Generator().manual_seed(seed)
    norm = policy.obs_normalizer
    x = norm.mean + torch.randn(n, norm.mean.shape[-1], generator=g) * 2 * norm.std  # raw observations, a wide spread
    return x.float()


def test_export_equals_act_inference(policy, run):
    obs = _obs(policy, 256, 1)
    with torch.no_grad():
        ref = policy.act_inference(obs).numpy()
    got = run(obs.numpy())
    assert got.shape == (256, 12) and got.dtype == np.float32
    np.testing.assert_allclose(got, ref, atol=1e-5, rtol=0)
    assert np.abs(ref).max() > 0.1  # the comparison is not between near-zero outputs


@pytest.mark.parametrize("batch", [1, 1000])
def test_dynamic_batch(policy, run, batch):
    obs = _obs(policy, batch, 2)
    with torch.no_grad():
        ref = policy.act_inference(obs).numpy()
    got = run(obs.numpy())
    assert got.shape == (batch, 12)
    np.testing.assert_allclose(got, ref, atol=1e-5, rtol=0)


def test_metadata(exported):
    from crossloco.robot.description import load_robot

    for fmt, path in exported.items():
        meta = json.loads(Path(str(path) + ".json").read_text())
        assert meta["model"]["format"] == fmt and meta["model"]["file"] == path.name
        assert meta["model"]["check"]["max_abs_diff"] <= 1e-5
        obs = meta["observation"]
        stop = 0
        for part in obs["parts"]:  # the parts tile [0, 238) in order, no gap, no overlap
            assert part["start"] == stop and part["stop"] - part["start"] == part["size"] > 0
            stop = part["stop"]
        # the shipped policy observes e_root (the default): [s_r | x_h | e_root]
        assert stop == obs["size"] == 238 == meta["model"]["input"]["shape"][1]
        assert obs["groups"] == {"s_r": [0, 47], "x_h": [47, 235], "e_root": [235, 238]}
        assert [p["name"] for p in obs["parts"][-2:]] == ["e_root.position", "e_root.heading"]
        names = {p["name"]: (p["start"], p["stop"]) for p in obs["parts"]}
        assert names["s_r.joint_pos"] == (5, 17) and names["s_r.prev_action"] == (35, 47)
        assert names["x_h[3].keypoint_vel"] == (47 + 3 * 47 + 29, 235)
        assert [p["offset_s"] for p in obs["parts"] if p["name"].endswith(".root_height") and "x_h" in p["name"]] \
            == pytest.approx([1 / 30, 2 / 30, 1 / 3, 1.0])
        aliengo = load_robot("aliengo")  # the shipped policy's robot; its config predates EnvConfig.robot
        assert meta["robot"]["name"] == "aliengo" and meta["joint_names"] == list(aliengo.joints)
        assert meta["action"]["default_pose"] == list(aliengo.default_joint_pos)
        assert meta["action"]["scale"] == aliengo.action_scale and meta["action"]["clip"] == 100.0
        assert (meta["pd"]["kp"], meta["pd"]["kd"]) == (40.0, 2.0)
        assert meta["policy_hz"] == pytest.approx(50.0)
        src = meta["source"]
        from crossloco.learn.checkpoint import load

        saved = load(CHECKPOINT)
        assert (src["iteration"], src["env_steps"]) == (saved["iteration"], saved["env_steps"])
        assert Path(src["file"]) == CHECKPOINT.resolve()


def test_bad_checkpoint_fails_cleanly(tmp_path):
    missing = tmp_path / "no_such_run"
    out = tmp_path / "policy.pt"
    r = CliRunner().invoke(cli, ["export", "policy", str(missing), "--out", str(out)])
    assert r.exit_code != 0 and str(missing) in r.output and "Traceback" not in r.output
    damaged = tmp_path / "damaged.pt"
    damaged.write_bytes(b"not a checkpoint")
    r = CliRunner().invoke(cli, ["export", "policy", str(damaged), "--out", str(out)])
    assert r.exit_code != 0 and str(damaged) in r.output and len(r.output.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["damaged.pt"]  # no model, no JSON, no temp file


def test_bad_format_and_path(tmp_path):
    r = _export(tmp_path / "policy.bin")
    assert r.exit_code != 0 and "--format" in r.output
    r = _export(tmp_path / "policy.pt", "--format", "tflite")
    assert r.exit_code != 0 and "tflite" in r.output
    blocker = tmp_path / "file"
    blocker.write_text("")
    r = _export(blocker / "policy.pt")  # a file where a folder must be
    assert r.exit_code != 0 and "cannot write" in r.output and "Traceback" not in r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_onnx_without_onnx_names_the_package(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "onnx", None)  # `import onnx` raises ImportError
    r = _export(tmp_path / "policy.onnx")
    assert r.exit_code != 0 and "onnx" in r.output and "pip install" in r.output
    assert len(r.output.strip().splitlines()) == 1 and not any(tmp_path.iterdir())


def test_help():
    r = CliRunner().invoke(cli, ["export", "policy", "--help"])
    assert r.exit_code == 0 and "RUN_OR_CHECKPOINT" in r.output and "--format" in r.output and "OUT.json" in r.output


def test_layout_without_e_root_is_the_papers_235():
    """Policies trained with the paper's input (``crossloco-paper``, or saved before e_root) export 235 inputs."""
    from crossloco.export.policy import observation_layout

    with_root, without = observation_layout(root_error=True), observation_layout(root_error=False)
    assert without["size"] == 235 and without["groups"] == {"s_r": [0, 47], "x_h": [47, 235]}
    assert without["parts"] == with_root["parts"][: len(without["parts"])]  # e_root only appends
    assert with_root["size"] == 238
