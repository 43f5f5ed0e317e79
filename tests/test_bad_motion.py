"""Motion input: non-physical clips are flagged by ``data inspect`` and refused by training with the file named;
extensions match whatever their case; clips are named by their path under the motion set's root, so two files of
one name in different folders stay apart (splits, reports, exports), while a flat folder's names stay the stems."""

from pathlib import Path

import pytest
from click.testing import CliRunner

from crossloco.cli.main import cli
from crossloco.motion.clips import clip_file_stem, clip_names, default_motions, find_clips, held_out, load_clips
from crossloco.motion.human import MAX_EXTENT_M, MAX_JOINT_SPEED, physical_problems

WALK = default_motions() / "walk.bvh"


def _edited(frame_edit) -> str:
    """walk.bvh with ``frame_edit(k, values)`` applied to each frame's channel values (the root's X position first)."""
    head, motion = WALK.read_text().split("MOTION\n", 1)
    lines = motion.splitlines()
    frames = [" ".join(frame_edit(k, line.split())) for k, line in enumerate(lines[2:])]
    return head + "MOTION\n" + "\n".join(lines[:2] + frames) + "\n"


@pytest.fixture(scope="module")
def motions(tmp_path_factory):
    root = tmp_path_factory.mktemp("motions")
    (root / "bad").mkdir()
    (root / "bad" / "far.bvh").write_text(_edited(lambda k, v: ["1e30", *v[1:]]))  # root x 1e30 cm in every frame
    # the root 5 m further along from the middle of the clip on: a teleport
    (root / "bad" / "jump.bvh").write_text(_edited(lambda k, v: [str(float(v[0]) + 500 * (k > 120)), *v[1:]]))
    (root / "bad" / "WALK.BVH").write_text(WALK.read_text())
    for sub in ("a", "b"):
        (root / "nested" / sub).mkdir(parents=True)
        (root / "nested" / sub / "walk.bvh").write_text(WALK.read_text())
    (root / "nested" / "a" / "run.BVH").write_text((default_motions() / "run.bvh").read_text())
    return root


def test_a_far_and_a_jumping_clip_are_non_physical(motions, tmp_path):
    far, jump, fine = load_clips([motions / "bad" / "far.bvh", motions / "bad" / "jump.bvh", WALK],
                                 cache_dir=tmp_path, check=False)
    assert f"more than {MAX_EXTENT_M:g} m" in physical_problems(far)[0]
    assert f"more than {MAX_JOINT_SPEED:g} m/s" in physical_problems(jump)[0] and "between frames" in physical_problems(jump)[0]
    assert physical_problems(fine) == []


def test_every_shipped_clip_is_physical(tmp_path):
    for clip in load_clips(find_clips(default_motions()), cache_dir=tmp_path, check=False):
        assert physical_problems(clip) == [], clip.name


def test_load_clips_refuses_a_non_physical_clip_naming_its_file(motions, tmp_path):
    with pytest.raises(ValueError, match=rf"^{motions / 'bad' / 'far.bvh'}: a joint 1e\+28 m from the origin"):
        load_clips([WALK, motions / "bad" / "far.bvh"], cache_dir=tmp_path)


def test_data_inspect_flags_them_and_exits_non_zero(motions):
    r = CliRunner().invoke(cli, ["data", "inspect", str(motions / "bad")])
    assert r.exit_code == 1, r.output
    rows = {line.split()[0]: line for line in r.output.splitlines()[1:-1]}
    assert "unusable: a joint 1e+28 m from the origin" in rows["far.bvh"]
    assert "unusable: a joint jumps" in rows["jump.bvh"]
    assert rows["WALK.BVH"].rstrip().endswith("-")
    assert r.output.splitlines()[-1].startswith("1 usable clip") and "2 unusable" in r.output


def test_training_refuses_a_non_physical_clip_and_names_it(motions, tmp_path):
    only = tmp_path / "set"
    only.mkdir()
    for name in ("far.bvh", "WALK.BVH"):
        (only / name).write_text((motions / "bad" / name).read_text())
    r = CliRunner().invoke(cli, ["train", "--motions", str(only), "--out", str(tmp_path / "run"), "--num-envs", "2",
                                 "--iterations", "1", "--set", f"motion.cache_dir={tmp_path / 'cache'}"])
    assert r.exit_code == 1 and (r.exception is None or isinstance(r.exception, SystemExit)), r.output
    assert f"Error: {only / 'far.bvh'}: a joint 1e+28 m from the origin" in r.output
    assert not (tmp_path / "run").exists()


def test_extensions_match_whatever_their_case(motions):
    assert sorted(f.name for f in find_clips(motions / "bad")) == ["WALK.BVH", "far.bvh", "jump.bvh"]
    assert clip_names(motions / "bad") == ["WALK", "far", "jump"]


def test_clips_of_one_name_in_two_folders_are_named_apart(motions):
    names = clip_names(motions / "nested")
    assert names == ["a/run", "a/walk", "b/walk"]
    assert len({clip_file_stem(n) for n in names}) == 3 and "/" not in clip_file_stem("a/walk")
    flags = held_out(names, 0.4)
    assert len(flags) == 3 and any(flags) and not all(flags)  # three clips to split, not two


def test_a_flat_folder_keeps_its_stems_and_a_list_names_by_the_common_folder(motions, tmp_path):
    assert clip_names(default_motions()) == [f.stem for f in find_clips(default_motions())]
    assert clip_names(WALK) == ["walk"]
    listed = tmp_path / "list.txt"
    listed.write_text(f"{motions / 'nested' / 'a' / 'walk.bvh'}\n{motions / 'nested' / 'b' / 'walk.bvh'}\n")
    assert clip_names(listed) == ["a/walk", "b/walk"]
    flat = tmp_path / "flat.txt"
    flat.write_text(f"{default_motions() / 'walk.bvh'}\n{default_motions() / 'run.bvh'}\n")
    assert clip_names(flat) == ["walk", "run"]


def test_the_motion_library_and_the_split_use_those_names(motions, tmp_path):
    from crossloco.config import MotionConfig
    from crossloco.motion.clips import resolve_split
    from crossloco.sim.motion_library import MotionLibrary

    cfg = MotionConfig(motions=str(motions / "nested"), cache_dir=str(tmp_path), holdout_clips=("b/walk",))
    lib = MotionLibrary.from_path(cfg=cfg)
    assert [c.name for c in lib.clips] == ["a/run", "a/walk", "b/walk"] and lib.held_out_names == ["b/walk"]
    assert resolve_split(cfg).train_clips == ("a/run", "a/walk")


def test_batch_exports_write_one_file_per_clip(motions, tmp_path):
    from crossloco.cli.rollouts import clip_names, export_jobs

    jobs = export_jobs(None, True, tmp_path / "pages", clip_names(motions / "nested"), (".html",), ".html")
    assert [(n, p.name) for n, p in jobs] == [("a/run", "a__run.html"), ("a/walk", "a__walk.html"),
                                              ("b/walk", "b__walk.html")]


def test_the_batch_index_links_are_url_encoded(tmp_path):
    from crossloco.export.html_player import write_index

    metrics = {"ACR": 0.5, "RTR": 0.5, "termination": "time_out", "frames": 10, "duration_s": 0.2, "completion": 1.0}
    entries = [{"clip": name, "href": f"{name}.html", "metrics": metrics}
               for name in ("javascript:alert(1)", "a b#c?d", "walk")]
    index = write_index(entries, tmp_path / "index.html")
    text = Path(index).read_text()
    assert 'href="./javascript%3Aalert%281%29.html"' in text
    assert 'href="./a%20b%23c%3Fd.html"' in text and 'href="./walk.html"' in text
    assert 'href="javascript:' not in text
