"""Small synthetic clips written in real formats, for tests that need files (no real recordings)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

CMU_COLUMNS = 117  # 3 root position + 38 joints x 3
SOURCE_FPS = 120  # what the exp-map reader assumes for the CMU layout


def write_expmap(path: Path, frames: int, seed: int, jump_at: int | None = None,
                 amplitude: float = 0.8) -> np.ndarray:
    """A smooth clip in the CMU benchmark layout (120 fps); returns the values written (frames, 117)."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames)[:, None] / SOURCE_FPS
    freq = rng.uniform(0.5, 2.0, size=(1, CMU_COLUMNS))
    phase = rng.uniform(0, 2 * np.pi, size=(1, CMU_COLUMNS))
    values = amplitude * np.sin(2 * np.pi * freq * t + phase)
    if jump_at is not None:
        values[jump_at:, 10] += 5.0  # a 5 rad step between frames jump_at - 1 and jump_at
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, values, delimiter=",", fmt="%.8f")
    return values


def write_layout(root: Path, frames: int = 400) -> Path:
    """train/{walking,running}/*_n.txt and test/walking/walking_1.txt."""
    for i in (1, 2, 3):
        write_expmap(root / "train" / "walking" / f"walking_{i}.txt", frames, seed=i)
    write_expmap(root / "train" / "running" / "running_1.txt", frames, seed=10)
    write_expmap(root / "train" / "running" / "running_2.txt", frames, seed=11)
    write_expmap(root / "test" / "walking" / "walking_1.txt", frames, seed=20)
    write_expmap(root / "test" / "running" / "running_1.txt", frames, seed=21)
    return root


# ----------------------------------------------------------------------------------------------
# benchmark protocol layouts (prepare --protocol): H3.6M exp-map and AMASS .npz

H36M_COLUMNS = 99  # 3 root position + 32 joints x 3
H36M_FPS = 50  # the SRNN release's rate (protocols.md §0.1)


def smooth_values(frames: int, columns: int, seed: int, amplitude: float = 0.8, fps: float = 50.0) -> np.ndarray:
    """(frames, columns) sums of slow sines with random phases: smooth, bounded, different per seed."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames)[:, None] / fps
    freq = rng.uniform(0.3, 1.5, size=(1, columns))
    phase = rng.uniform(0, 2 * np.pi, size=(1, columns))
    return amplitude * np.sin(2 * np.pi * freq * t + phase)


def write_h36m_file(path: Path, rows: int, seed: int) -> np.ndarray:
    """One H3.6M exp-map file (99 columns, 50 Hz); returns the values written (rows, 99)."""
    values = smooth_values(rows, H36M_COLUMNS, seed, fps=H36M_FPS)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, values, delimiter=",", fmt="%.8f")
    return values


def write_h36m_layout(root: Path, rows: int = 400, actions: tuple[str, ...] = ("walking", "eating"),
                      subjects: tuple[str, ...] = ("S1", "S5", "S6", "S7", "S8", "S9", "S11"),
                      row_counts: dict[tuple[str, str, int], int] | None = None) -> Path:
    """<root>/S<n>/<action>_<1|2>.txt for every subject, action and both subactions; `rows` rows each
    unless row_counts[(subject, action, subaction)] says otherwise (0: the file is not written)."""
    row_counts = row_counts or {}
    seed = 100
    for subject in subjects:
        for action in actions:
            for sub in (1, 2):
                seed += 1
                n = row_counts.get((subject, action, sub), rows)
                if n:
                    write_h36m_file(root / subject / f"{action}_{sub}.txt", n, seed)
    return root


AMASS_POSE_COLUMNS = 156  # SMPL-H: 52 joints x 3 axis-angle


def write_amass_npz(path: Path, frames: int, fps: float, seed: int) -> np.ndarray:
    """One AMASS SMPL-H file (poses, trans, mocap_framerate, betas, gender); returns poses (frames, 156)."""
    poses = smooth_values(frames, AMASS_POSE_COLUMNS, seed, amplitude=0.5, fps=fps)
    trans = smooth_values(frames, 3, seed + 1, amplitude=0.3, fps=fps)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, poses=poses, trans=trans, mocap_framerate=np.float64(fps),
             betas=np.zeros(16), gender=np.array("neutral"))
    return poses
