"""What a new user meets first: help text that quotes the defaults the commands run with, values that make no
sense refused before any work, a missing GPU named as such, progress bars only on a terminal, and no Warp noise."""

import io
import os
import re
import subprocess
import sys
import time

import click
import pytest
import torch
from click.testing import CliRunner

from crossloco.cli.main import cli
from crossloco.cli.options import check_device
from crossloco.config import EnvConfig, MotionConfig, SolverConfig
from crossloco.core.progress import first_run_note, progress

from .conftest import REPO

POLICY = REPO / "data" / "checkpoints" / "crossloco_synthetic.pt"


def _help(*args) -> str:
    r = CliRunner().invoke(cli, [*args, "--help"], terminal_width=200)
    assert r.exit_code == 0, r.output
    return " ".join(r.output.split())  # one line: click wraps the text


# ---- help text against the values the commands use ------------------------------------------------------------


def test_sim_bench_help_quotes_the_solver_settings_it_runs_with(monkeypatch):
    import crossloco.sim.bench

    used = {}
    monkeypatch.setattr(crossloco.sim.bench, "bench", lambda sizes, device, steps, warmup, cfg, log: used.setdefault("cfg", cfg))
    r = CliRunner().invoke(cli, ["sim", "bench", "--num-envs", "1"])
    assert r.exit_code == 0, r.output
    solver = used["cfg"].solver
    text = _help("sim", "bench")
    quoted = {k: int(re.search(pattern + r" \(default (\d+)\)", text).group(1)) for k, pattern in
              [("iterations", "Solver iterations"), ("ls_iterations", "Line-search iterations")]}
    assert quoted == {k: getattr(solver, k) for k in quoted}
    for pattern in ("Contact capacity per world", "Constraint-row capacity per world"):  # sized per robot when None
        assert f"{pattern} (default: the robot's worst case)" in text
    assert solver.nconmax is None and solver.njmax is None
    assert quoted["ls_iterations"] == SolverConfig().ls_iterations  # and the run's header says the same
    assert f"{solver.ls_iterations} ls it" in r.output


def test_export_policy_help_describes_the_default_input_first():
    from crossloco.export.policy import observation_layout

    offsets = MotionConfig().future_offsets_s
    default = observation_layout(offsets, EnvConfig().observe_root_error)
    other = observation_layout(offsets, not EnvConfig().observe_root_error)
    sizes = [int(n) for n in re.findall(r"\(batch, (\d+)\)", _help("export", "policy"))]
    assert sizes[:2] == [default["size"], other["size"]]  # the default layout first, then the other one
    g = default["groups"]
    parts = re.search(r"\[s_r \((\d+)\) \| x_h \((\d+)\) \| e_root \((\d+)\)\]", _help("export", "policy")).groups()
    assert [int(p) for p in parts] == [b - a for a, b in (g["s_r"], g["x_h"], g["e_root"])]


def test_export_video_prints_the_frames_the_gif_has(tmp_path, monkeypatch):
    import crossloco.cli.rollouts as m
    from PIL import Image

    from crossloco.learn.trained import load_trained

    runner = load_trained(POLICY, num_envs=1)
    monkeypatch.setattr(m, "trained_policy", lambda *a, **k: runner)
    gif = tmp_path / "walk.gif"
    r = CliRunner().invoke(cli, ["export", "video", str(POLICY), "--clip", "walk", "--seconds", "0.4", "--fps", "20",
                                 "--panel-px", "64", "--out", str(gif)])
    assert r.exit_code == 0, r.output
    frames, fps = re.search(r"(\d+) frames at ([\d.]+) fps", r.output).groups()
    with Image.open(gif) as im:
        assert int(frames) == im.n_frames == 8  # 0.4 s at 20 fps, from 20 policy steps at 50 Hz
        assert float(fps) == pytest.approx(1000 / im.info["duration"])
    assert "20 policy steps" in r.output
    assert "%|" not in r.output  # no terminal: no bars


# ---- values that make no sense -----------------------------------------------------------------------------------

BAD = [
    (["sim", "bench", "--num-envs", "0"], "--num-envs"),
    (["sim", "bench", "--steps", "0"], "--steps"),
    (["sim", "bench", "--warmup", "-1"], "--warmup"),
    (["sim", "bench", "--ls-iterations", "0"], "--ls-iterations"),
    (["export", "usd", str(POLICY), "--clip", "walk", "--out", "x.usda", "--seconds", "0"], "--seconds"),
    (["export", "video", str(POLICY), "--clip", "walk", "--out", "x.gif", "--seconds", "-1"], "--seconds"),
    (["export", "video", str(POLICY), "--clip", "walk", "--out", "x.gif", "--fps", "0"], "--fps"),
    (["export", "video", str(POLICY), "--clip", "walk", "--out", "x.gif", "--fps", "nan"], "--fps"),
    (["export", "video", str(POLICY), "--clip", "walk", "--out", "x.gif", "--panel-px", "0"], "--panel-px"),
    (["drive", str(POLICY), "--source", "stdin", "--stale", "0"], "--stale"),
    (["drive", str(POLICY), "--source", "stdin", "--seconds", "-2"], "--seconds"),
    (["data", "preview", "data/synthetic/walk.bvh", "--fps", "0"], "--fps"),
    (["data", "preview", "data/synthetic/walk.bvh", "--start", "-1"], "--start"),
    (["asset", "build", "--urdf", "x.urdf", "--stiffness", "0"], "--stiffness"),
]


@pytest.mark.parametrize("args,option", BAD, ids=[" ".join(a[:2] + a[-2:]) for a, _ in BAD])
def test_nonsense_values_are_refused_before_any_work(args, option, tmp_path, monkeypatch):
    import crossloco.sim.bench

    monkeypatch.chdir(tmp_path)  # relative outputs land here: none may appear
    monkeypatch.setattr(crossloco.sim.bench, "bench", lambda *a, **k: pytest.fail("sim bench started"))
    r = CliRunner().invoke(cli, [str(REPO / a) if a.startswith("data/") else a for a in args])
    assert r.exit_code == 2, r.output
    error = [line for line in r.output.splitlines() if line.startswith("Error:")]
    assert len(error) == 1 and option in error[0], r.output
    assert list(tmp_path.iterdir()) == []


# ---- devices -----------------------------------------------------------------------------------------------------


def _gpus(monkeypatch, n):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: n > 0)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: n)


def test_check_device(monkeypatch):
    _gpus(monkeypatch, 0)
    assert check_device("cpu") == "cpu"
    for dev in ("cuda:0", "cuda"):
        with pytest.raises(click.BadParameter, match=r"no CUDA GPU found.*--device cpu"):
            check_device(dev)
    _gpus(monkeypatch, 1)
    assert check_device("cuda:0") == "cuda:0" and check_device("cuda") == "cuda"
    with pytest.raises(click.BadParameter, match=r"cuda:3: this machine has 1 CUDA device \(cuda:0\).*--device cpu"):
        check_device("cuda:3")
    _gpus(monkeypatch, 2)
    assert check_device("cuda:1") == "cuda:1"
    with pytest.raises(click.BadParameter, match=r"has 2 CUDA devices \(cuda:0 \.\. cuda:1\)"):
        check_device("cuda:2")
    for bad in ("gpu", "cuda:x", "cpu:0", ""):
        with pytest.raises(click.BadParameter, match="not a device"):
            check_device(bad)


@pytest.mark.parametrize("args", [["sim", "bench"], ["export", "usd", str(POLICY), "--clip", "walk", "--out", "x.usda"],
                                  ["export", "video", str(POLICY), "--clip", "walk", "--out", "x.gif"]])
def test_a_missing_gpu_is_named_before_any_work(args, monkeypatch, tmp_path):
    import crossloco.cli.rollouts as m
    import crossloco.sim.bench

    _gpus(monkeypatch, 0)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(crossloco.sim.bench, "bench", lambda *a, **k: pytest.fail("sim bench started"))
    monkeypatch.setattr(m, "trained_policy", lambda *a, **k: pytest.fail("the env was built"))
    r = CliRunner().invoke(cli, [*args, "--device", "cuda:0"])
    assert r.exit_code == 2 and "cuda:0: no CUDA GPU found" in r.output and "--device cpu" in r.output, r.output
    assert "4096 envs" not in r.output and list(tmp_path.iterdir()) == []


# ---- progress ----------------------------------------------------------------------------------------------------


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_bars_only_on_a_terminal_and_never_when_quiet():
    for stream, quiet, shown in [(io.StringIO(), False, False), (_Terminal(), True, False), (_Terminal(), False, True)]:
        with progress(5, desc="steps", unit="step", quiet=quiet, file=stream) as bar:
            for _ in range(5):
                bar.update()
        for _ in progress(range(3), desc="wrapped", quiet=quiet, file=stream):
            pass
        text = stream.getvalue()
        if shown:  # count, rate and ETA
            assert "steps: 100%" in text and "5/5" in text and "step/s" in text and "<00:00" in text
            assert "3/3" in text
        else:
            assert text == ""


def test_first_run_note_only_when_the_block_is_slow():
    fast, slow, piped, quiet = _Terminal(), _Terminal(), io.StringIO(), _Terminal()
    with first_run_note(file=fast, after_s=0.5):
        pass
    for stream, q in ((slow, False), (piped, False), (quiet, True)):
        with first_run_note(file=stream, after_s=0.05, quiet=q):
            time.sleep(0.3)
    assert fast.getvalue() == "" and piped.getvalue() == "" and quiet.getvalue() == ""
    assert "loading Warp kernels" in slow.getvalue() and "done after" in slow.getvalue()


# ---- Warp's console noise ----------------------------------------------------------------------------------------

README_SNIPPET = """
import torch
from crossloco.sim.env import QuadrupedEnv

env = QuadrupedEnv(num_envs=16, device="cpu")
obs, rewards, dones, info = env.step(torch.zeros(16, 12))
print(tuple(obs["s_r"].shape))
from warp._src.logger import log_warning
log_warning("a real warning stays")  # what Warp says when something is wrong must still get through
"""


def test_readme_env_snippet_prints_no_warp_noise():
    text = (REPO / "README.md").read_text()
    assert 'QuadrupedEnv(num_envs=16, device="cpu")' in text  # the snippet README shows
    env = {k: v for k, v in os.environ.items() if k != "CROSSLOCO_VERBOSE"}
    p = subprocess.run([sys.executable, "-c", README_SNIPPET], cwd=REPO, capture_output=True, text=True, timeout=600,
                       env=env)
    out = p.stdout + p.stderr
    assert p.returncode == 0, out[-3000:]
    assert "(16, 47)" in p.stdout
    assert not re.search(r"^Module .* load", out, re.M), out[-3000:]
    assert "Warp 1." not in out and "CUDA driver" not in out, out[-3000:]
    assert "a real warning stays" in p.stderr


def test_follow_sets_the_bar_from_a_progress_callback():
    """``follow(bar)`` is the callback evaluate and sim2sim report through: done of total, and a label if given."""
    import io

    from crossloco.core.progress import follow, progress

    with progress(None, file=io.StringIO()) as bar:
        advance = follow(bar)
        advance(3, 10)
        assert (bar.n, bar.total) == (3, 10)
        advance(4, 10, "walk")
        assert (bar.n, bar.total, bar.postfix) == (4, 10, "walk")
