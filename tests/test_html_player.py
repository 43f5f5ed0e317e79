"""The HTML player (crossloco.export.html_player, `crossloco export html`, `crossloco view`): the page carries the
Recording exactly, and in a real browser (headless Chromium through selenium) it plays it offline.

Without Chromium, chromedriver or selenium the browser tests skip; with CI=true they fail instead.
``python tests/test_html_player.py docs/player.png`` takes the README's screenshot with the same browser.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import shutil
import sys
import webbrowser
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

pytest.importorskip("pxr")

from crossloco.cli.main import cli  # noqa: E402
from crossloco.export.html_player import (LEG_COLORS, collider_shapes, decode_array, episode_metrics, page_data,
                                          page_html, planned_steps, read_page_data, root_reference, write_html)
from crossloco.export.rollout import record  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
POLICY = REPO / "data" / "checkpoints" / "crossloco_synthetic.pt"
SECONDS = 1.0


@pytest.fixture(scope="module")
def trained(one_torch_thread):
    from crossloco.learn.trained import load_trained

    return load_trained(POLICY, num_envs=1)


@pytest.fixture(scope="module")
def walk(trained):
    return record(trained.task, trained.policy, trained.mappers, "walk", seconds=SECONDS)


@pytest.fixture(scope="module")
def walk_page(tmp_path_factory, trained, walk):
    out = tmp_path_factory.mktemp("player") / "walk.html"
    write_html(walk, out, policy=str(POLICY), reference=root_reference(trained.task, walk),
               planned=planned_steps(trained.task, "walk", SECONDS))
    return out


@pytest.fixture(scope="module")
def fall(walk):
    """The walk recording relabelled as ending in a fall, to check how the page shows it."""
    terminal = walk.rewards[-1].copy()
    return dataclasses.replace(walk, termination="fall", terminal_rewards=terminal)


@pytest.fixture(scope="module")
def fall_page(tmp_path_factory, fall):
    out = tmp_path_factory.mktemp("player-fall") / "fall.html"
    write_html(fall, out, policy="fall-test", planned=4 * fall.num_frames)
    return out


# ---------------------------------------------------------------------------------------------------- the data
def test_embedded_body_transforms_equal_the_recording(walk, walk_page):
    data = read_page_data(walk_page.read_text(encoding="utf-8"))
    arrays = data["arrays"]
    assert data["frames"] == walk.num_frames == 50 and data["clip"] == "walk" and data["fps"] == walk.fps
    assert data["body_names"] == walk.body_names and data["termination"] == walk.termination
    for key, ours in (("body_pos", walk.body_pos), ("body_quat", walk.body_quat), ("human_pos", walk.human_pos),
                      ("rewards", walk.rewards)):
        got = decode_array(arrays[key])
        np.testing.assert_array_equal(got, ours.astype(np.float32), err_msg=key)  # bit for bit, as float32
        np.testing.assert_allclose(got, ours, atol=1e-6, rtol=1e-6, err_msg=key)  # and float32 loses little
    assert data["human_parents"] == [int(p) for p in walk.human_parents]


def test_colliders_are_the_simulated_shapes(trained, walk):
    """The page's boxes, spheres and cylinders are the shapes Newton simulates, in the same body frames."""
    import newton

    from crossloco.core.rotations import quat_to_matrix

    shapes = collider_shapes(walk.body_names)
    m = trained.task.env.model
    body, kind = m.shape_body.numpy(), m.shape_type.numpy()
    scale, xform, labels = m.shape_scale.numpy(), m.shape_transform.numpy(), list(m.shape_label)
    nb = trained.task.env.bodies_per_env
    sim = [i for i in range(len(body)) if 0 <= body[i] < nb]
    assert len(shapes) == len(sim) == 17
    by_name = {(s["body"], s["name"]): s for s in shapes}
    for i in sim:
        s = by_name[(int(body[i]), labels[i].rsplit("/", 1)[-1])]
        t = newton.GeoType(int(kind[i]))
        size = {newton.GeoType.BOX: 2 * scale[i], newton.GeoType.SPHERE: scale[i][[0, 0, 0]],
                newton.GeoType.CYLINDER: np.array([scale[i][0], scale[i][0], 2 * scale[i][1]])}[t]
        assert s["shape"] == {newton.GeoType.BOX: "box", newton.GeoType.SPHERE: "sphere",
                              newton.GeoType.CYLINDER: "cylinder"}[t]
        expect = np.eye(4)
        expect[:3, :3] = quat_to_matrix(xform[i][3:7].astype(np.float64)) * size
        expect[:3, 3] = xform[i][:3]
        np.testing.assert_allclose(np.array(s["matrix"]).reshape(4, 4).T, expect, atol=2e-6, err_msg=labels[i])
        leg = walk.body_names[s["body"]].split("_")[0]
        assert s["color"] == LEG_COLORS.get(leg, s["color"])


def test_root_reference_is_the_envs(trained, walk):
    """s̄_root recomputed on the host equals what the env's root_reference held at each step."""
    import torch

    task = trained.task
    task.start_episodes(task.motion.names.index("walk"), env_ids=[0])
    obs, got = task.observations(), []
    with torch.no_grad():
        for _ in range(6):
            obs, *_ = task.step(trained.policy.act_inference(obs))
            got.append(task.env.root_reference[0, :4].double().cpu().numpy().copy())
    np.testing.assert_allclose(root_reference(task, walk)[:6], np.array(got), atol=2e-6)


def test_episode_metrics(walk, fall):
    m = episode_metrics(walk, planned=50)
    assert m["played_steps"] == m["planned_steps"] == 50 and m["completion"] == 1.0 and m["upright"]
    assert m["ACR"] == pytest.approx(walk.rewards[:, 1].mean(), abs=1e-6)
    assert m["RTR"] == pytest.approx(walk.rewards[:, 2].mean(), abs=1e-6)
    # a fall: the step that ended the episode counts as played, the steps after it count 0
    f = episode_metrics(fall, planned=200)
    assert f["played_steps"] == 51 and f["planned_steps"] == 200 and not f["upright"]
    cpd = np.append(fall.rewards[:, 1], fall.terminal_rewards[1])
    assert f["ACR"] == pytest.approx(cpd.sum() / 200, abs=1e-6) and f["ACR_played"] == pytest.approx(cpd.mean(), abs=1e-6)


def test_a_ten_second_page_is_small(walk):
    """A 10 s clip (500 frames) fits in 2 MB."""
    idx = np.arange(500) % walk.num_frames
    long = dataclasses.replace(walk, body_pos=walk.body_pos[idx], body_quat=walk.body_quat[idx],
                               joint_angles=walk.joint_angles[idx], actions=walk.actions[idx], rewards=walk.rewards[idx],
                               human_pos=walk.human_pos[idx], clip_frames=idx + 1)
    size = len(page_html(page_data(long, str(POLICY), reference=np.zeros((500, 4)))).encode())
    assert size < 2 * 1024 * 1024, size


def test_page_is_self_contained(walk_page):
    text = walk_page.read_text(encoding="utf-8")
    assert "<script src" not in text and "<link" not in text and "@import" not in text
    assert "http://" not in text and "https://" not in text
    data = read_page_data(text)
    assert {"ACR", "RTR", "completion", "speed_mps", "ref_speed_mps"} <= set(data["metrics"])


# ---------------------------------------------------------------------------------------------------- the commands
def test_export_html_cli(tmp_path):
    out = tmp_path / "walk.html"
    r = CliRunner().invoke(cli, ["export", "html", str(POLICY), "--clip", "walk", "--seconds", "0.2", "--out", str(out),
                                 "--quiet"])
    assert r.exit_code == 0, r.output
    assert "wrote" in r.output and "ACR" in r.output
    data = read_page_data(out.read_text(encoding="utf-8"))
    assert data["frames"] == 10 and data["policy"] == str(POLICY) and data["metrics"]["planned_steps"] == 10


@pytest.fixture
def built(monkeypatch, trained):
    """The CLI's env build replaced by the module's (one env, the same policy): the commands' own logic runs."""
    from crossloco.cli import rollouts

    monkeypatch.setattr(rollouts, "built", lambda *args, **kwargs: trained)
    return rollouts


def test_export_html_batch(tmp_path, built):
    out = tmp_path / "pages"
    r = CliRunner().invoke(cli, ["export", "html", str(POLICY), "--batch", "--seconds", "0.1", "--out", str(out),
                                 "--quiet"])
    assert r.exit_code == 0, r.output
    pages = sorted(p.stem for p in out.glob("*.html") if p.name != "index.html")
    assert pages == sorted(built.clip_names(None))
    index = (out / "index.html").read_text(encoding="utf-8")
    for name in pages:
        assert f'href="./{name}.html"' in index  # a link to a file beside the index (page_href)
        assert read_page_data((out / f"{name}.html").read_text(encoding="utf-8"))["index_href"] == "index.html"


def test_export_html_refuses_bad_arguments(tmp_path):
    run = lambda *a: CliRunner().invoke(cli, ["export", "html", str(POLICY), *a])  # noqa: E731
    assert "unknown clip 'nope'" in run("--clip", "nope", "--out", str(tmp_path / "a.html")).output
    assert "must end in .html" in run("--clip", "walk", "--out", str(tmp_path / "a.txt")).output
    assert "exclude each other" in run("--clip", "walk", "--batch", "--out", str(tmp_path)).output
    assert "is a folder" in run("--batch", "--out", str(tmp_path / "a.html")).output


def test_view_without_display_prints_the_path(monkeypatch, built):
    for var in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(var, raising=False)
    opened = []
    monkeypatch.setattr(webbrowser, "open", lambda url: opened.append(url) or True)
    r = CliRunner().invoke(cli, ["view", str(POLICY), "--clip", "walk", "--seconds", "0.1", "--quiet"])
    assert r.exit_code == 0, r.output
    assert not opened and "no display" in r.output
    path = Path(r.output.split("open ", 1)[1].split(" in a browser")[0])
    assert path.is_file() and read_page_data(path.read_text(encoding="utf-8"))["frames"] == 5
    shutil.rmtree(path.parent)


def test_view_opens_the_browser(monkeypatch, built):
    monkeypatch.setenv("DISPLAY", ":0")
    opened = []
    monkeypatch.setattr(webbrowser, "open", lambda url: opened.append(url) or True)
    r = CliRunner().invoke(cli, ["view", str(POLICY), "--clip", "walk", "--seconds", "0.1", "--quiet"])
    assert r.exit_code == 0, r.output
    assert len(opened) == 1 and opened[0].startswith("file://") and "opened it" in r.output
    shutil.rmtree(Path(opened[0].removeprefix("file://")).parent)


# ---------------------------------------------------------------------------------------------------- in a browser
BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def _missing_browser(reason: str):
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"CI=true but the browser tests cannot run: {reason} "
                    "(apt-get install chromium chromium-driver; pip install selenium)")
    pytest.skip(f"no headless browser: {reason}")


def chrome_driver(width: int = 1100, height: int = 700):
    """Headless Chromium with console and network logging, or None with the reason it cannot start."""
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        return None, "selenium is not installed"
    binary = next((shutil.which(b) for b in BROWSERS if shutil.which(b)), None)
    driver_path = shutil.which("chromedriver")
    if binary is None or driver_path is None:
        return None, f"{'chromium' if binary is None else 'chromedriver'} not found on PATH"
    opts = webdriver.ChromeOptions()
    opts.binary_location = binary
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", f"--window-size={width},{height}",
                "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-background-networking",
                "--no-first-run", "--hide-scrollbars", "--force-device-scale-factor=1"):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL", "performance": "ALL"})
    driver = webdriver.Chrome(service=Service(driver_path), options=opts)
    # the page's own size (--window-size counts the window, not the viewport)
    driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                           {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})
    return driver, ""


@pytest.fixture(scope="module")
def browser():
    driver, reason = chrome_driver()
    if driver is None:
        _missing_browser(reason)
    driver.set_page_load_timeout(30)
    yield driver
    driver.quit()


def open_page(driver, path: Path):
    """Load ``path`` from file:// paused at frame 0; waits until the player says it is ready."""
    from selenium.webdriver.support.ui import WebDriverWait

    driver.get(path.resolve().as_uri() + "#paused")
    WebDriverWait(driver, 20).until(lambda d: d.execute_script("return !!(window.crossloco && window.crossloco.ready)"))


def scrub_to(driver, k: int) -> None:
    """Seek through the page's own scrubber (set its value, fire "input"), then wait for frame k to be drawn."""
    from selenium.webdriver.support.ui import WebDriverWait

    driver.execute_script("const s = document.getElementById('scrubber'); s.value = String(arguments[0]);"
                          "s.dispatchEvent(new Event('input', {bubbles: true}));", k)
    WebDriverWait(driver, 10).until(lambda d: d.execute_script("return window.crossloco.renderedFrame()") == k)


def view_png(driver) -> np.ndarray:
    from PIL import Image

    png = driver.find_element("id", "view").screenshot_as_png
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int16)


def test_page_loads_offline_without_errors(browser, walk_page):
    browser.get_log("performance"), browser.get_log("browser")  # drop what earlier pages left
    open_page(browser, walk_page)
    assert browser.execute_script("return window.crossloco.webgl()"), "no WebGL context in headless Chromium"
    scrub_to(browser, 5)
    errors = [e for e in browser.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]
    assert not errors, errors
    requests = []
    for entry in browser.get_log("performance"):
        msg = json.loads(entry["message"])["message"]
        if msg["method"] == "Network.requestWillBeSent":
            requests.append(msg["params"]["request"]["url"])
    page = walk_page.resolve().as_uri()
    assert requests and all(u.split("#")[0] == page for u in requests), requests  # the page itself, nothing else


def test_frame_count_is_the_recordings(browser, walk, walk_page):
    open_page(browser, walk_page)
    assert browser.execute_script("return window.crossloco.frameCount()") == walk.num_frames
    assert int(browser.find_element("id", "scrubber").get_attribute("max")) == walk.num_frames - 1


def test_first_and_last_frames_differ(browser, walk, walk_page):
    open_page(browser, walk_page)
    scrub_to(browser, 0)
    first = view_png(browser)
    scrub_to(browser, walk.num_frames - 1)
    last = view_png(browser)
    for img in (first, last):  # not blank: a scene, not one colour
        assert img.std() > 5 and len(np.unique(img.reshape(-1, 3), axis=0)) > 50
    assert np.abs(first - last).mean() > 0.5


def test_the_clip_scale_explains_itself(browser, walk, walk_page):
    """The side panel's "clip scale" is the recording's factor, and hovering the term says what it is."""
    open_page(browser, walk_page)
    terms = browser.find_elements("css selector", "#info dt")
    term = next(t for t in terms if t.text == "clip scale")
    value = browser.execute_script("return arguments[0].nextElementSibling.textContent", term)
    assert float(value) == pytest.approx(walk.meta["clip_scale"], abs=5e-4)
    assert "standing base height over the human's standing hip height" in term.get_attribute("title")


def test_seeking_shows_the_recorded_base(browser, walk, walk_page):
    open_page(browser, walk_page)
    for k in (7, walk.num_frames // 2, walk.num_frames - 1, 0):
        scrub_to(browser, k)
        base = np.array(browser.execute_script("return window.crossloco.basePosition()"), dtype=np.float64)
        np.testing.assert_array_equal(base.astype(np.float32), walk.body_pos[k, 0].astype(np.float32))
        np.testing.assert_allclose(base, walk.body_pos[k, 0], atol=1e-6)
        assert browser.find_element("id", "hud-frame").text == str(k)


def test_play_button_plays_and_pauses(browser, walk_page):
    from selenium.webdriver.support.ui import WebDriverWait

    open_page(browser, walk_page)
    scrub_to(browser, 0)
    from selenium.webdriver.support.ui import Select

    Select(browser.find_element("id", "speed")).select_by_value("0.25")  # the clip lasts 4 s: still playing below
    button = browser.find_element("id", "play")
    button.click()
    WebDriverWait(browser, 10).until(lambda d: d.execute_script("return window.crossloco.renderedFrame()") > 3)
    button.click()
    assert browser.execute_script("return window.crossloco.playing()") is False
    assert 3 < browser.execute_script("return window.crossloco.frame()") < 40


def test_a_fall_shows_a_banner_and_a_mark(browser, fall, fall_page):
    open_page(browser, fall_page)
    scrub_to(browser, 0)
    assert not browser.find_element("id", "banner").is_displayed()
    mark = browser.find_element("id", "end-mark")
    assert "bad" in mark.get_attribute("class")
    scrub_to(browser, fall.num_frames - 1)
    banner = browser.find_element("id", "banner")
    assert banner.is_displayed() and banner.text.startswith("Fell at") and "bad" in banner.get_attribute("class")
    assert "51 / 200" in browser.find_element("id", "metrics").text  # played / planned steps


# ---------------------------------------------------------------------------------------------------- README screenshot
def _screenshot(out: Path, clip: str = "walk", seconds: float = 6.0, frame: int = 150) -> None:
    """The README's picture of the player: ``clip`` at ``frame`` in a 1280 x 860 page, as a small PNG."""
    import tempfile

    from PIL import Image

    from crossloco.learn.trained import load_trained

    trained = load_trained(POLICY, num_envs=1)
    rec = record(trained.task, trained.policy, trained.mappers, clip, seconds=seconds)
    with tempfile.TemporaryDirectory() as tmp:
        page = write_html(rec, Path(tmp) / f"{clip}.html", policy=str(POLICY.relative_to(REPO)),
                          reference=root_reference(trained.task, rec), planned=planned_steps(trained.task, clip, seconds))
        driver, reason = chrome_driver(1280, 860)
        if driver is None:
            raise SystemExit(f"no headless browser: {reason}")
        try:
            open_page(driver, page)
            scrub_to(driver, min(frame, rec.num_frames - 1))
            png = driver.get_screenshot_as_png()
        finally:
            driver.quit()
    img = Image.open(io.BytesIO(png)).convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT)
    img.save(out, optimize=True)
    print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB)")


if __name__ == "__main__":
    _screenshot(Path(sys.argv[1] if len(sys.argv) > 1 else REPO / "docs" / "player.png"))
