"""The 3-D player and the video: the HTML drawn by headless Chromium (Debian's ``chromium``), its projection
checked against the NumPy camera, two frames that differ, no script errors; the video's frame count."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from mobilebody.cli import main
from mobilebody.report.viewer import frame_target, project, scene_of

DATA = Path(__file__).resolve().parents[1] / "data" / "btkdata"
MOTION, STATIC = DATA / "PiG_Motion-FlatFoot-Full.c3d", DATA / "PiG_Calibration-FlatFoot-Full.c3d"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
WINDOW = (900, 650)


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    out = tmp_path_factory.mktemp("viewer")
    for model in ("pig", "mobilebody"):
        assert main(["kinematics", str(MOTION), "--static", str(STATIC), "--model", model,
                     "--out", str(out / model)]) == 0
    return out


def _chromium(*arguments: str) -> str:
    result = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                             f"--window-size={WINDOW[0]},{WINDOW[1]}", *arguments],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    return result.stdout


def _status(html: Path, frame: int) -> dict:
    dom = _chromium("--dump-dom", f"{html.as_uri()}#frame={frame}&height=480")
    return json.loads(re.search(r'<pre id="status">(.*?)</pre>', dom, re.S).group(1).replace("&quot;", '"'))


@pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium (CI installs it)")
def test_the_player_draws_the_skeleton_where_the_camera_puts_it(outputs, tmp_path, capsys):
    import matplotlib.image as mpimg

    html = tmp_path / "view.html"
    assert main(["view", str(outputs / "pig"), str(outputs / "mobilebody"), "--out", str(html)]) == 0
    assert "pig (" in capsys.readouterr().out
    scene = scene_of(outputs / "pig", outputs / "mobilebody")
    shots = []
    for frame in (scene.first_frame + 60, scene.first_frame + 200):
        status = _status(html, frame)
        assert status["frame"] == frame and status["errors"] == []
        k = frame - scene.first_frame
        # the page's projection is the NumPy camera's
        names, bones = scene.models[0][1], scene.models[0][2]
        joints = {(m, b): xy for m, b, xy in status["joints"]}
        origins = project(bones[k, :, 0], frame_target(scene, k), size=(status["width"], status["height"]))
        for name, expected in zip(names, origins):
            if np.isfinite(expected).all():
                np.testing.assert_allclose(joints[(scene.models[0][0], name)], expected, atol=1.5)
        shot = tmp_path / f"shot{frame}.png"
        _chromium(f"--screenshot={shot}", f"{html.as_uri()}#frame={frame}&height=480")
        pixels = mpimg.imread(shot)[..., :3]
        canvas_top = status["top"]
        # drawn where the knee and hip joint centres project: not background in a 5-pixel box
        for name in ("LFE", "RFE", "PEL"):
            x, y = joints[(scene.models[0][0], name)]
            box = pixels[canvas_top + y - 5:canvas_top + y + 6, x - 5:x + 6]
            assert (box.min(axis=-1) < 0.8).any(), name
        shots.append(pixels)
    assert np.abs(shots[0] - shots[1]).mean() > 1e-3        # the two frames differ


def test_the_video_has_the_trial_s_frames_and_they_are_not_blank(outputs, tmp_path):
    import cv2

    video = tmp_path / "walk.mp4"
    assert main(["view", str(outputs / "pig"), "--out", str(tmp_path / "v.html"), "--video", str(video)]) == 0
    capture = cv2.VideoCapture(str(video))
    frames = []
    while True:
        ok, image = capture.read()
        if not ok:
            break
        frames.append(image)
    scene = scene_of(outputs / "pig")
    assert len(frames) == scene.n_frames
    for image in (frames[0], frames[len(frames) // 2], frames[-1]):
        assert (image < 200).any(axis=-1).mean() > 0.002           # drawn
    assert np.abs(frames[0].astype(float) - frames[len(frames) // 2]).mean() > 0.1
    gif = tmp_path / "walk.gif"
    assert main(["view", str(MOTION), "--out", str(tmp_path / "w.html"), "--video", str(gif), "--stride", "10"]) == 0
    from PIL import Image

    with Image.open(gif) as animation:
        assert animation.n_frames == -(-scene.n_frames // 10)


def test_bad_view_arguments_stop_with_one_line(tmp_path, capsys):
    assert main(["view", str(MOTION), "--out", str(tmp_path / "x.png")]) == 1
    assert ".html" in capsys.readouterr().err
    assert main(["view", str(tmp_path / "missing.c3d"), "--out", str(tmp_path / "x.html")]) == 1
    assert "missing.c3d" in capsys.readouterr().err
    assert main(["view", str(MOTION), "--out", str(MOTION)]) == 1
    assert not (tmp_path / "x.html").exists()


@pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium (CI installs it)")
def test_the_tibia_device_is_drawn_where_the_trial_has_it(tmp_path):
    from mobilebody.synthetic.lab import generate, write_session

    paths = write_session(generate(460, strides=3), tmp_path / "s")
    html = tmp_path / "walk.html"
    assert main(["view", str(paths["walk"]), "--out", str(html)]) == 0
    scene = scene_of(paths["walk"])
    assert [side for side, _ in scene.device] == ["L", "R"]
    status = _status(html, scene.first_frame + 50)
    assert status["device"] == 2 and status["errors"] == []
    plain = _status(_plain_viewer(tmp_path), 200)
    assert plain["device"] == 0


def _plain_viewer(tmp_path) -> Path:
    out = tmp_path / "btk.html"
    assert main(["view", str(MOTION), "--out", str(out)]) == 0
    return out
