"""Animations of motion windows: the observed frames, the prediction, and the ground truth as a ghost.

A `Panel` is one window: observed axis-angle frames (S, J, 3), the predicted continuation (T, J, 3)
and, where known, the true continuation (T, J, 3), on the clip's own skeleton. `render` draws one
or several panels side by side into a GIF (matplotlib + Pillow) or, when ffmpeg is installed, an
MP4.

What the pictures show
- Joint positions by forward kinematics on the clip's skeleton, in place: the root stays at the
  origin (its rotation is kept), because the models predict rotations only and a translation held
  during the prediction would make the ghost drift away from the prediction.
- The skeleton's up axis (``Skeleton.up_axis``: y for the CMU and Human3.6M exp-map sets, BVH and
  ASF/AMC, z for AMASS) is drawn up, by a proper rotation (never a mirror) of the world axes.
  The aspect is equal, the limits fixed over the animation and the scale shared by all panels.
- Observed frames in blues, predicted frames in reds/oranges, the ground truth in grey under the
  prediction. The subject's left limbs are the darker shade, the right limbs the lighter; a joint's
  side comes from its name (``left``/``right`` in it, or an ``l``/``r`` prefix whose mirrored name
  is also a joint: ``lfemur``/``rfemur``, ``LHipJoint``/``RHipJoint``, but not ``lowerback``).
- Every frame carries its number, its time in seconds and, in the prediction, the time since the
  last observed frame. The camera looks at the subject's front from 35 degrees to its left.

Playback is real time. GIF frame delays are whole multiples of 10 ms, and browsers replace delays
under 20 ms with 100 ms, so a 60 fps window is shown every `step`-th frame with the smallest
integer step whose delay ``step * 1000 / fps`` reaches 20 ms (2 at 60 fps: 33.3 ms); the delays
are rounded cumulatively to 10 ms (30, 40, 30, ...) so that the total stays exact. MP4 shows every
frame at the window's own fps. The last frame is held for `RenderConfig.end_hold_s` before the
loop starts again.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from motionpred import formats
from motionpred._io import atomic_path
from motionpred.dataset import PreparedData, WindowDataset
from motionpred.errors import MotionpredError
from motionpred.predict import Predictor
from motionpred.skeleton import Skeleton

GIF_DELAY_UNIT_MS = 10  # GIF stores frame delays in hundredths of a second
MIN_GIF_DELAY_MS = 20  # browsers show shorter delays as 100 ms
OUTPUT_SUFFIXES = (".gif", ".mp4")
GIF_COLORS = 128  # one shared palette for all frames: no flicker between frames
NEAR_WHITE = 245  # palette entries with every channel at least this are the white background
CAMERA_ELEVATION_DEG = 12.0
CAMERA_SIDE_DEG = 35.0  # azimuth from the subject's front towards its left: a three-quarter view
DEFAULT_AZIMUTH_DEG = -60.0  # matplotlib's default, when the skeleton has no left/right joints
LIMIT_MARGIN = 1.08  # the axes reach this much beyond the farthest joint
MIN_WIDTH_SHARE = 0.8  # the floor is at least this share of the motion's height wide
BOX_ZOOM = 1.2  # matplotlib's 3D box leaves wide margins; this fills the panel
FLOOR_LINES = 7  # grid lines per direction on the floor
SIDES = ("left", "right", "centre")

# (left, right, centre) bone colours per phase: left darker, right lighter
OBSERVED_COLORS = ("#1f4e9c", "#5fa8f0", "#20304a")
PREDICTED_COLORS = ("#c0262d", "#ff9a3c", "#6b1a1a")
TRUTH_COLOR = "#9a9a9a"
TRUTH_ALPHA = 0.75
BONE_WIDTH = 2.6
TRUTH_WIDTH = 4.0  # the ghost is drawn wider than the prediction, so both stay visible where they agree
FLOOR_COLOR = "#d9d9d9"
LEGEND_INCHES = 0.6  # room below the panels for the legend
HEADER_SHARE = 0.17  # top share of a panel for its title and frame counter


@dataclass
class RenderConfig:
    panel_inches: float = 4.0  # width and height of one panel
    dpi: int = 100  # pixels per inch: a panel is panel_inches * dpi pixels square
    end_hold_s: float = 0.6  # the last frame stays this long before the animation loops
    columns: int | None = None  # panels per row (None: up to 3 per row)


@dataclass
class Panel:
    """One window to animate. Rotations in axis-angle radians."""

    title: str
    skeleton: Skeleton
    fps: float
    observed: np.ndarray  # (S, J, 3)
    predicted: np.ndarray  # (T, J, 3)
    truth: np.ndarray | None = None  # (T, J, 3), the true continuation when known

    @property
    def num_frames(self) -> int:
        return len(self.observed) + len(self.predicted)


@dataclass
class RenderResult:
    path: Path
    frames: int  # frames written
    source_frames: int  # frames of the window(s)
    step: int  # every step-th source frame was written
    duration_ms: list[int]  # delay of each written frame (GIF); the last includes the end hold
    seconds: float  # wall-clock time spent rendering


# ----------------------------------------------------------------------------------------------
# panels from data

def window_panel(predictor: Predictor, data: PreparedData, split: str, index: int,
                 observed: int | None = None, title: str | None = None) -> Panel:
    """Panel of window `index` of a split: the model's prediction and the true continuation.

    observed: how many of the src_len observed frames to show (None: all); the model always sees
    all of them."""
    if predictor.src_len != data.src_len or predictor.tgt_len != data.tgt_len:
        raise MotionpredError(f"the model maps {predictor.src_len} -> {predictor.tgt_len} frames, "
                              f"{data.root} has windows of {data.src_len} -> {data.tgt_len}")
    if not predictor.skeleton.same_structure(data.skeleton):
        raise MotionpredError(f"the model was trained on another skeleton ({predictor.num_joints} joints) "
                              f"than {data.root} has ({data.num_joints} joints)")
    dset = WindowDataset(data, split)
    if not 0 <= index < len(dset):
        raise MotionpredError(f"window {index} out of range: the {split} split of {data.root} has "
                              f"{len(dset)} windows" + (f" (0..{len(dset) - 1})" if len(dset) else ""))
    src, tgt = dset[index]  # (S, J*3), (T, J*3)
    num_joints = data.num_joints
    src = src.reshape(len(src), num_joints, 3)
    pred = predictor.predict(src[None])[0].double().cpu().numpy()  # (T, J, 3)
    clip, start = (int(v) for v in dset.index[index])
    if title is None:
        title = f"{predictor.name or 'model'}\n{data.clips[clip]['name']} @ {start}"
    return Panel(title=title, skeleton=data.skeleton, fps=data.fps,
                 observed=_last(src.double().numpy(), observed), predicted=pred,
                 truth=tgt.reshape(len(tgt), num_joints, 3).double().numpy())


def file_panel(predictor: Predictor, path: str | os.PathLike, start: int | None = None,
               input_format: str | None = None, observed: int | None = None,
               title: str | None = None) -> Panel:
    """Panel of a mocap file, resampled to the model's fps, on the file's own skeleton.

    start None: the model continues the file's last src_len frames (no ground truth). start s:
    it sees frames s .. s + src_len - 1, and the frames after them, where the file has them, are
    the ground truth."""
    motion = formats.load(path, format=input_format)
    if not motion.skeleton.same_structure(predictor.skeleton):
        raise MotionpredError(
            f"{path}: its skeleton ({motion.num_joints} joints: {', '.join(motion.skeleton.names[:4])}, ...) "
            f"is not the one the model was trained on ({predictor.num_joints} joints)")
    motion = motion.resample(predictor.fps)
    src_len, tgt_len = predictor.src_len, predictor.tgt_len
    first = motion.num_frames - src_len if start is None else start
    if first < 0 or first + src_len > motion.num_frames:
        raise MotionpredError(f"{path}: {motion.num_frames} frames at {predictor.fps:g} fps; the model "
                              f"needs {src_len} observed frames" +
                              ("" if start is None else f" from frame {start}"))
    src = motion.rotations[first:first + src_len]  # (S, J, 3)
    pred = predictor.predict(torch.as_tensor(src, dtype=torch.float32)[None])[0].double().cpu().numpy()
    truth = None
    if start is not None and first + src_len + tgt_len <= motion.num_frames:
        truth = motion.rotations[first + src_len:first + src_len + tgt_len]
    if title is None:
        title = f"{predictor.name or 'model'}\n{Path(path).name} @ {first}"
    return Panel(title=title, skeleton=motion.skeleton, fps=predictor.fps,
                 observed=_last(src, observed), predicted=pred, truth=truth)


def _last(frames: np.ndarray, count: int | None) -> np.ndarray:
    if count is None:
        return frames
    if not 1 <= count <= len(frames):
        raise MotionpredError(f"observed frames to show must be 1..{len(frames)}, got {count}")
    return frames[-count:]


# ----------------------------------------------------------------------------------------------
# geometry

def joint_sides(names: Sequence[str]) -> list[str]:
    """"left", "right" or "centre" for each joint name (see the module docstring)."""
    known = set(names)
    swap = {"l": "r", "r": "l", "L": "R", "R": "L"}
    sides = []
    for name in names:
        low = name.lower()
        if "left" in low:
            sides.append("left")
        elif "right" in low:
            sides.append("right")
        elif name[:1] in swap and swap[name[0]] + name[1:] in known:
            sides.append("left" if name[0] in "lL" else "right")
        elif (m := re.search(r"[_.]([lLrR])$", name)) and name[:m.start(1)] + swap[m.group(1)] in known:
            sides.append("left" if m.group(1) in "lL" else "right")
        else:
            sides.append("centre")
    return sides


def up_rotation(up_axis: str) -> np.ndarray:
    """(3, 3) proper rotation taking the world's up axis to plot z (matplotlib's 3D up)."""
    if up_axis == "z":
        return np.eye(3)
    if up_axis == "y":
        return np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # (x, y, z) -> (x, -z, y)
    if up_axis == "x":
        return np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]])  # (x, y, z) -> (y, z, x)
    raise MotionpredError(f"unknown up axis {up_axis!r}; known: x, y, z")


def plot_positions(skeleton: Skeleton, aa: np.ndarray) -> np.ndarray:
    """(T, J, 3) axis-angle -> (T, J, 3) joint positions in plot axes (z up), root in place."""
    return skeleton.positions(aa) @ up_rotation(skeleton.up_axis).T


def facing_azimuth(positions: np.ndarray, sides: Sequence[str]) -> float:
    """Azimuth (degrees) of a camera in front of the subject, CAMERA_SIDE_DEG to its left.

    positions (J, 3) in plot axes. The subject's left is the mean of its left joints minus the
    mean of its right joints; with z up, front = left x up."""
    side = np.asarray(sides)
    if not ((side == "left").any() and (side == "right").any()):
        return DEFAULT_AZIMUTH_DEG
    left = positions[side == "left"].mean(0) - positions[side == "right"].mean(0)
    front = np.cross(left, [0.0, 0.0, 1.0])
    if np.hypot(front[0], front[1]) < 1e-9:
        return DEFAULT_AZIMUTH_DEG
    return math.degrees(math.atan2(front[1], front[0])) + CAMERA_SIDE_DEG


def gif_schedule(num_frames: int, fps: float, end_hold_s: float) -> tuple[np.ndarray, list[int]]:
    """Which source frames a GIF shows and each one's delay (ms), for real-time playback.

    Frames are taken every `step` frames counted back from the last one (so the final predicted
    frame is always shown); delays are the cumulative real times rounded to GIF's 10 ms unit."""
    step = max(1, math.ceil(MIN_GIF_DELAY_MS * fps / 1000 - 1e-9))
    shown = np.arange(num_frames - 1, -1, -step)[::-1]  # (N,)
    ticks = np.round(np.arange(len(shown) + 1) * step * 1000 / fps / GIF_DELAY_UNIT_MS) * GIF_DELAY_UNIT_MS
    delays = np.diff(ticks).astype(int)
    delays = np.maximum(delays, MIN_GIF_DELAY_MS)
    delays[-1] += int(round(end_hold_s * 1000 / GIF_DELAY_UNIT_MS)) * GIF_DELAY_UNIT_MS
    return shown, delays.tolist()


# ----------------------------------------------------------------------------------------------
# drawing

@dataclass
class _PanelArtists:
    panel: Panel
    positions: np.ndarray  # (S + T, J, 3), plot axes
    truth: np.ndarray | None  # (T, J, 3), plot axes
    bones: list[tuple[int, int, int]]  # (parent, child, side index) of bones with a length
    lines: list  # one Line2D per bone, the skeleton
    ghost: list  # one Line2D per bone, the ground truth
    status: object  # Text: frame counter of this panel


def _bones(skeleton: Skeleton) -> list[tuple[int, int, int]]:
    sides = joint_sides(skeleton.names)
    out = []
    for child in range(1, len(skeleton)):
        if np.linalg.norm(skeleton.offsets[child]) > 0:  # zero-length bones draw nothing
            out.append((int(skeleton.parents[child]), child, SIDES.index(sides[child])))
    return out


def _check_panels(panels: Sequence[Panel]) -> None:
    if not panels:
        raise MotionpredError("nothing to render: no panel")
    fps = {p.fps for p in panels}
    if len(fps) > 1:
        raise MotionpredError(f"panels of different frame rates cannot share an animation: "
                              f"{', '.join(f'{f:g}' for f in sorted(fps))} fps")
    for p in panels:
        j = len(p.skeleton)
        for name, arr in (("observed", p.observed), ("predicted", p.predicted), ("truth", p.truth)):
            if arr is not None and (arr.ndim != 3 or arr.shape[1:] != (j, 3)):
                raise MotionpredError(f"panel {p.title!r}: {name} must be (frames, {j}, 3), got {arr.shape}")


def render(panels: Sequence[Panel], out: str | os.PathLike, config: RenderConfig | None = None) -> RenderResult:
    """Animate the panels side by side into `out` (.gif, or .mp4 when ffmpeg is installed).

    Panels share the frame rate; a panel shorter than the longest holds its last frame. Written
    atomically (a temporary file, then a rename)."""
    t0 = time.perf_counter()
    config = config or RenderConfig()
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in OUTPUT_SUFFIXES:
        raise MotionpredError(f"{out}: cannot write {suffix or 'files without an extension'}; "
                              f"animations are {', '.join(OUTPUT_SUFFIXES)}")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise MotionpredError(f"{out}: MP4 needs ffmpeg, which is not installed (on PATH); write a .gif instead")
    _check_panels(panels)
    fps = panels[0].fps
    num_frames = max(p.num_frames for p in panels)
    if suffix == ".gif":
        shown, delays = gif_schedule(num_frames, fps, config.end_hold_s)
    else:
        shown, delays = np.arange(num_frames), []
    fig, canvas, artists = _figure(panels, config)
    try:
        with atomic_path(out) as tmp:
            if suffix == ".gif":
                _write_gif(fig, canvas, artists, shown, delays, tmp)
            else:
                _write_mp4(fig, artists, shown, fps, config, tmp)
    finally:
        fig.clear()
    step = int(shown[1] - shown[0]) if len(shown) > 1 else 1
    return RenderResult(path=out, frames=len(shown), source_frames=num_frames, step=step,
                        duration_ms=delays, seconds=time.perf_counter() - t0)


def _figure(panels: Sequence[Panel], config: RenderConfig):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.legend_handler import HandlerTuple
    from matplotlib.lines import Line2D
    import mpl_toolkits.mplot3d  # noqa: F401  (registers the 3d projection)

    columns = config.columns or min(len(panels), 3)
    rows = math.ceil(len(panels) / columns)
    legend_inches = LEGEND_INCHES
    fig = Figure(figsize=(columns * config.panel_inches, rows * config.panel_inches + legend_inches),
                 dpi=config.dpi, facecolor="white")
    canvas = FigureCanvasAgg(fig)
    bottom = legend_inches / (rows * config.panel_inches + legend_inches)
    cell_w, cell_h = 1.0 / columns, (1.0 - bottom) / rows  # figure fractions of one panel

    all_positions = []
    for p in panels:
        frames = np.concatenate([p.observed, p.predicted])  # (S + T, J, 3)
        pos = plot_positions(p.skeleton, frames)
        truth = None if p.truth is None else plot_positions(p.skeleton, p.truth)
        all_positions.append((pos, truth))
    # One scale for every panel, from the largest extents of any of them. The box is as tall as
    # the motion and as wide as needed (at least MIN_WIDTH_SHARE of the height), with the same
    # length per unit on every axis: equal aspect without a mostly empty cube around a person.
    extents = np.array([np.ptp(np.concatenate([a for a in pt if a is not None]), axis=(0, 1))
                        for pt in all_positions])  # (P, 3)
    height = float(extents[:, 2].max()) * LIMIT_MARGIN or 1.0
    half = max(float(extents[:, :2].max()) * LIMIT_MARGIN, MIN_WIDTH_SHARE * height) / 2

    artists = []
    for k, (p, (pos, truth)) in enumerate(zip(panels, all_positions)):
        # the top of each panel holds its title and frame counter; the 3D box fills the rest
        x0, y0 = (k % columns) * cell_w, bottom + (rows - 1 - k // columns) * cell_h
        ax = fig.add_axes((x0, y0, cell_w, cell_h * (1 - HEADER_SHARE)), projection="3d", computed_zorder=False)
        both = np.concatenate([a for a in (pos, truth) if a is not None])  # (N, J, 3)
        centre = (both.min((0, 1)) + both.max((0, 1))) / 2
        floor = float(both[..., 2].min())
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(floor, floor + height)
        ax.set_box_aspect((2 * half, 2 * half, height), zoom=BOX_ZOOM)
        ax.set_axis_off()
        sides = joint_sides(p.skeleton.names)
        ax.view_init(elev=CAMERA_ELEVATION_DEG, azim=facing_azimuth(pos[0], sides))
        grid = np.linspace(-half, half, FLOOR_LINES)
        for g in grid:
            ax.plot([centre[0] + g] * 2, [centre[1] - half, centre[1] + half], [floor] * 2,
                    color=FLOOR_COLOR, lw=0.8, zorder=0)
            ax.plot([centre[0] - half, centre[0] + half], [centre[1] + g] * 2, [floor] * 2,
                    color=FLOOR_COLOR, lw=0.8, zorder=0)
        bones = _bones(p.skeleton)
        ghost = [ax.plot([], [], [], color=TRUTH_COLOR, alpha=TRUTH_ALPHA, lw=TRUTH_WIDTH,
                         solid_capstyle="round", zorder=1)[0] for _ in bones]
        lines = [ax.plot([], [], [], lw=BONE_WIDTH, solid_capstyle="round", zorder=2)[0] for _ in bones]
        fig.text(x0 + cell_w / 2, y0 + cell_h - 0.02 * cell_h, p.title, ha="center", va="top", fontsize=10)
        status = fig.text(x0 + cell_w / 2, y0 + cell_h * (1 - HEADER_SHARE), "", ha="center", va="bottom",
                          fontsize=9, family="monospace")
        artists.append(_PanelArtists(p, pos, truth, bones, lines, ghost, status))

    def pair(colors):
        return tuple(Line2D([], [], color=c, lw=BONE_WIDTH + 1) for c in colors[:2])

    handles = [pair(OBSERVED_COLORS), pair(PREDICTED_COLORS),
               Line2D([], [], color=TRUTH_COLOR, alpha=TRUTH_ALPHA, lw=TRUTH_WIDTH)]
    labels = ["observed", "predicted", "ground truth"]
    fig.legend(handles, labels, loc="lower center", ncol=3, frameon=False, fontsize=9,
               handler_map={tuple: HandlerTuple(ndivide=None, pad=0.3)}, handlelength=3.0,
               columnspacing=1.2, borderaxespad=1.2)
    fig.text(0.5, 0.012, "darker: the subject's left   lighter: right", ha="center", va="bottom",
             fontsize=8, color="#555555")
    return fig, canvas, artists


def _update(artists: list[_PanelArtists], frame: int) -> None:
    """Show source frame `frame` (0-based over observed + predicted) in every panel."""
    for a in artists:
        p = a.panel
        n_obs = len(p.observed)
        f = min(frame, p.num_frames - 1)
        predicted = f >= n_obs
        colors = PREDICTED_COLORS if predicted else OBSERVED_COLORS
        pose = a.positions[f]  # (J, 3)
        for line, (parent, child, side) in zip(a.lines, a.bones):
            seg = pose[[parent, child]]  # (2, 3)
            line.set_data_3d(seg[:, 0], seg[:, 1], seg[:, 2])
            line.set_color(colors[side])
        truth = a.truth[f - n_obs] if predicted and a.truth is not None else None
        for line, (parent, child, _) in zip(a.ghost, a.bones):
            if truth is None:
                line.set_data_3d([], [], [])
            else:
                seg = truth[[parent, child]]
                line.set_data_3d(seg[:, 0], seg[:, 1], seg[:, 2])
        t = f / p.fps
        phase = f"predicted +{(f - n_obs + 1) / p.fps:.2f} s" if predicted else "observed"
        a.status.set_text(f"frame {f + 1:3d}/{p.num_frames}  {t:5.2f} s  {phase}")
        a.status.set_color(colors[0])


def _frame_rgb(canvas) -> np.ndarray:
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()  # (H, W, 3) uint8


def _write_gif(fig, canvas, artists, shown: np.ndarray, delays: list[int], path: Path) -> None:
    from PIL import Image

    frames = []
    for f in shown:
        _update(artists, int(f))
        frames.append(Image.fromarray(_frame_rgb(canvas)))
    # the palette comes from the first, middle and last frames together, so that both the
    # observed and the predicted colours are in it
    probe = [frames[0], frames[len(frames) // 2], frames[-1]]
    strip = Image.new("RGB", (probe[0].width, probe[0].height * len(probe)))
    for i, im in enumerate(probe):
        strip.paste(im, (0, i * im.height))
    palette = strip.quantize(colors=GIF_COLORS, method=Image.Quantize.MEDIANCUT)
    # median cut averages the background with antialiased edges (white becomes 252 grey), and
    # mapping to a palette matches colours coarsely, so every near-white entry is made white
    entries = np.array(palette.getpalette()[:3 * GIF_COLORS]).reshape(-1, 3)
    entries[entries.min(1) >= NEAR_WHITE] = 255
    palette.putpalette(entries.reshape(-1).tolist())
    paletted = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in frames]
    paletted[0].save(path, format="GIF", save_all=True, append_images=paletted[1:], duration=delays,
                     loop=0, disposal=1, optimize=False)


def _write_mp4(fig, artists, shown: np.ndarray, fps: float, config: RenderConfig, path: Path) -> None:
    from matplotlib.animation import FFMpegWriter

    writer = FFMpegWriter(fps=fps, codec="libx264", extra_args=[
        "-pix_fmt", "yuv420p", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"])  # yuv420p needs even sizes
    with writer.saving(fig, str(path), dpi=config.dpi):
        for f in shown:
            _update(artists, int(f))
            writer.grab_frame()
        # the end hold, as repeated frames (MP4 frames all last 1 / fps)
        for _ in range(int(round(config.end_hold_s * fps))):
            writer.grab_frame()
