"""Animations: GIF frames, size and timing, left/right sides, up axes, grids and user errors."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from PIL import Image

from motionpred import cli, render
from motionpred.dataset import PreparedData
from motionpred.errors import MotionpredError
from motionpred.evaluate import zero_velocity_predictor
from motionpred.formats import skeletons
from synthetic import write_expmap

SMALL = render.RenderConfig(panel_inches=2.0, dpi=60)  # 120 px panels: quick to draw


def gif_frames(path) -> tuple[list[np.ndarray], list[int], tuple[int, int]]:
    with Image.open(path) as im:
        frames, delays = [], []
        for k in range(im.n_frames):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB")))
            delays.append(im.info["duration"])
        return frames, delays, im.size


def test_gif_of_a_window_has_real_time_frames_that_differ(tiny_prepared, tmp_path):
    data = PreparedData(tiny_prepared)
    panel = render.window_panel(zero_velocity_predictor(data), data, "test", 0)
    assert panel.observed.shape == (20, 38, 3) and panel.predicted.shape == panel.truth.shape == (8, 38, 3)
    result = render.render([panel], tmp_path / "w.gif", SMALL)
    frames, delays, size = gif_frames(tmp_path / "w.gif")
    # 28 frames at 60 fps, every 2nd shown: 14, the last predicted frame among them
    assert result.source_frames == 28 and result.step == 2 and len(frames) == result.frames == 14
    assert size == (120, round((2.0 + render.LEGEND_INCHES) * 60))
    hold = round(SMALL.end_hold_s * 1000)
    assert sum(delays) - hold == pytest.approx(14 * 2 * 1000 / 60, abs=10)  # real time
    assert all(d % render.GIF_DELAY_UNIT_MS == 0 and d >= render.MIN_GIF_DELAY_MS for d in delays)
    distinct = {f.tobytes() for f in frames}
    assert len(distinct) == len(frames)  # the frame counter alone changes every frame
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).sum() > 1000  # the pose moved
    # above the legend: observed blues first, prediction reds at the end, on a white background
    first, last = frames[0][:120], frames[-1][:120]
    assert _has_color(first, render.OBSERVED_COLORS[0]) and not _has_color(first, render.PREDICTED_COLORS[0])
    assert _has_color(last, render.PREDICTED_COLORS[0]) and not _has_color(last, render.OBSERVED_COLORS[0])
    assert (first[0, 0] == 255).all()


def _has_color(frame: np.ndarray, hex_color: str, tol: int = 30) -> bool:
    rgb = np.array([int(hex_color[i:i + 2], 16) for i in (1, 3, 5)])
    return bool((np.abs(frame.astype(int) - rgb).max(-1) < tol).sum() > 5)


def test_grid_puts_panels_side_by_side_and_mp4_needs_ffmpeg(tiny_prepared, tmp_path, monkeypatch):
    data = PreparedData(tiny_prepared)
    zv = zero_velocity_predictor(data)
    panels = [render.window_panel(zv, data, "test", k, observed=6) for k in (0, 1, 2)]
    result = render.render(panels, tmp_path / "g.gif", SMALL)
    frames, _, size = gif_frames(tmp_path / "g.gif")
    assert size == (3 * 120, round((2.0 + render.LEGEND_INCHES) * 60))
    assert len(frames) == result.frames == 7  # (6 + 8) frames, every 2nd
    monkeypatch.setattr(render.shutil, "which", lambda name: None)
    with pytest.raises(MotionpredError, match="ffmpeg"):
        render.render(panels, tmp_path / "g.mp4", SMALL)
    with pytest.raises(MotionpredError, match="animations are"):
        render.render(panels, tmp_path / "g.png", SMALL)
    assert not (tmp_path / "g.mp4").exists()


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="ffmpeg not installed: MP4 output is unavailable")
def test_mp4_when_ffmpeg_is_installed(tiny_prepared, tmp_path):
    data = PreparedData(tiny_prepared)
    result = render.render([render.window_panel(zero_velocity_predictor(data), data, "test", 0)],
                           tmp_path / "w.mp4", SMALL)
    assert result.frames == 28 and result.step == 1  # MP4 shows every frame at the window's fps
    header = (tmp_path / "w.mp4").read_bytes()[:12]
    assert header[4:8] == b"ftyp"


def test_file_panel_continues_a_file_on_its_own_skeleton(tiny_prepared, tmp_path):
    data = PreparedData(tiny_prepared)
    clip = tmp_path / "clip.txt"
    write_expmap(clip, 120, seed=5)  # 60 frames at 60 fps
    zv = zero_velocity_predictor(data)
    tail = render.file_panel(zv, clip)
    assert tail.truth is None and tail.observed.shape == (20, 38, 3) and tail.predicted.shape == (8, 38, 3)
    inside = render.file_panel(zv, clip, start=10)
    assert inside.truth.shape == (8, 38, 3)
    render.render([tail, inside], tmp_path / "f.gif", SMALL)
    assert gif_frames(tmp_path / "f.gif")[2][0] == 2 * 120
    with pytest.raises(MotionpredError, match="needs 20 observed frames from frame 50"):
        render.file_panel(zv, clip, start=50)


def test_gif_schedule_keeps_real_time():
    for fps, step in ((60, 2), (30, 1), (50, 1), (120, 3), (25, 1)):
        shown, delays = render.gif_schedule(145, fps, end_hold_s=0.0)
        assert shown[-1] == 144 and np.all(np.diff(shown) == step)
        assert sum(delays) == pytest.approx(len(shown) * step * 1000 / fps, abs=10)
        assert min(delays) >= render.MIN_GIF_DELAY_MS
    assert render.gif_schedule(10, 60, end_hold_s=0.5)[1][-1] >= 500


def test_joint_sides_from_names():
    cmu = skeletons.cmu_expmap_skeleton().names
    sides = dict(zip(cmu, render.joint_sides(cmu)))
    assert sides["lfemur"] == "left" and sides["rhumerus"] == "right"
    assert sides["lowerback"] == sides["lowerneck"] == sides["hips"] == "centre"
    bvh = ["Hips", "LHipJoint", "LeftUpLeg", "RHipJoint", "RightUpLeg", "LowerBack", "LThumb", "RThumb"]
    assert render.joint_sides(bvh) == ["centre", "left", "left", "right", "right", "centre", "left", "right"]
    smpl = render.joint_sides(skeletons.smpl_skeleton().names)
    assert smpl.count("left") == smpl.count("right") == 9
    assert render.joint_sides(["root", "hip_l", "hip_r", "Spine.L"]) == ["centre", "left", "right", "centre"]


@pytest.mark.parametrize("up", ["x", "y", "z"])
def test_up_axis_goes_up_without_mirroring(up):
    rot = render.up_rotation(up)
    assert np.allclose(rot @ rot.T, np.eye(3)) and np.linalg.det(rot) == pytest.approx(1.0)
    assert np.allclose(rot @ np.eye(3)["xyz".index(up)], [0, 0, 1])


def test_cmu_skeleton_stands_up_and_faces_the_camera():
    skel = skeletons.cmu_expmap_skeleton()
    pos = render.plot_positions(skel, np.zeros((1, len(skel), 3)))[0]  # rest pose
    head, toe = pos[skel.index("head_end")], pos[skel.index("ltoes_end")]
    assert head[2] - toe[2] > 0.9 * np.ptp(pos, axis=0).max()  # head above the toes: z is up
    azim = render.facing_azimuth(pos, render.joint_sides(skel.names))
    # the toes point at the subject's front; the camera sits within 90 degrees of it
    front = pos[skel.index("ltoes_end")] - pos[skel.index("lfoot")]
    camera = np.array([np.cos(np.radians(azim)), np.sin(np.radians(azim))])
    assert camera @ front[:2] > 0


def test_cli_render_and_its_errors(tiny_prepared, tmp_path, capsys):
    out = tmp_path / "cli.gif"
    args = ["render", "--model", "zero_velocity", "--data", str(tiny_prepared), "--size", "1.5", "--out", str(out)]
    assert cli.main(args + ["--window", "1"]) == 0
    assert out.is_file() and "frames shown" in capsys.readouterr().out
    assert cli.main(args[:-1] + [str(tmp_path / "bad.gif"), "--window", "999"]) == 2
    err = capsys.readouterr().err
    assert "window 999 out of range" in err and "Traceback" not in err
    assert not (tmp_path / "bad.gif").exists()
    assert cli.main(args + ["--window", "0,1", "--overwrite"]) == 2
    assert "--grid" in capsys.readouterr().err
    assert cli.main(["render", "--model", "zero_velocity", "--out", str(out), "--overwrite"]) == 2
    assert "--data" in capsys.readouterr().err
    assert cli.main(args + ["--window", "1"]) == 2  # the file exists: it is not replaced unasked
    assert "--overwrite" in capsys.readouterr().err
