"""The protocol registry, the test-window rules against protocols.md §5's reference values, and
`motionpred protocols`."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from motionpred import cli, protocols
from motionpred.errors import MotionpredError
from motionpred.protocols import windows

# protocols.md §5, H3.6M: action -> ((T1, T2) at 25 fps, SRNN draws of subaction 1, of subaction 2).
H36M_REFERENCE = {
    "walking": ((1500, 1261), (1087, 1145, 660, 201), (955, 332, 304, 54)),
    "eating": ((1638, 1166), (1426, 1087, 1329, 1145), (374, 156, 955, 332)),
    "smoking": ((1601, 1711), (1426, 1087, 1329, 1145), (1398, 1180, 955, 332)),
    "greeting": ((737, 1600), (402, 63, 305, 121), (1398, 1180, 955, 332)),
    "phoning": ((1639, 1043), (1426, 1087, 1329, 332), (374, 156, 121, 414)),
    "posing": ((1123, 943), (402, 63, 835, 955), (374, 156, 305, 121)),
    "purchases": ((1240, 1562), (1087, 955, 332, 304), (1180, 1145, 660, 201)),
    "sitting": ((1969, 1939), (1426, 1087, 1329, 1145), (1398, 1180, 955, 332)),
    "takingphoto": ((1663, 1391), (1426, 1180, 1145, 1438), (1087, 955, 332, 660)),
    "walkingdog": ((969, 1068), (402, 63, 305, 332), (374, 156, 121, 414)),
    "walkingtogether": ((1508, 1492), (1087, 1329, 1145, 660), (1180, 955, 332, 304)),
}
# §5's raw row counts of the same files (sub1, sub2).
H36M_RAW_ROWS = {
    "walking": (3000, 2521), "eating": (3276, 2331), "smoking": (3201, 3421), "greeting": (1474, 3199),
    "phoning": (3277, 2085), "posing": (2245, 1885), "purchases": (2479, 3124), "sitting": (3937, 3878),
    "takingphoto": (3325, 2782), "walkingdog": (1937, 2135), "walkingtogether": (3016, 2984),
}
# protocols.md §5, CMU test files: action -> (raw rows, T, the 8 LTD draws, "all" windows for I=10, O=25).
CMU_REFERENCE = {
    "basketball": (577, 289, (130, 102, 47, 140, 51, 33, 171, 105), 255),
    "jumping": (2086, 1043, (386, 358, 47, 140, 819, 289, 939, 105), 1009),
    "running": (163, 82, (2, 6, 4, 3, 1, 3, 1, 4), 48),
    "soccer": (598, 299, (130, 102, 47, 140, 51, 33, 171, 105), 265),
    "walking": (359, 180, (2, 102, 47, 12, 51, 33, 43, 60), 146),
    "washwindow": (2754, 1377, (1071, 1164, 939, 1129, 316, 644, 288, 185), 1343),
}
LTD_SRC, LONG_TGT = 10, 25  # LTD/PGBIG 3D: 10 observed -> 25 predicted


# --- the registry -----------------------------------------------------------------------------

def test_registry_names_and_get():
    assert protocols.names() == ["amass", "cmu-li", "cmu60", "h36m"]
    for name in protocols.names():
        assert protocols.get(name).name == name


def test_unknown_protocol_lists_the_known_ones():
    with pytest.raises(MotionpredError) as err:
        protocols.get("h3.6m")
    message = str(err.value)
    assert "'h3.6m'" in message and all(name in message for name in protocols.names()), message


@pytest.mark.parametrize("name", protocols.names())
def test_protocol_is_frozen_and_consistent(name):
    protocol = protocols.get(name)
    with pytest.raises(dataclasses.FrozenInstanceError):
        protocol.src_len = 1
    for rule in protocol.window_rules:  # every rule names a function of windows.py
        assert callable(getattr(windows, rule.function)), rule
    assert protocol.splits and protocol.window_rules and protocol.metrics
    assert all(0 <= k < protocol.tgt_len for k in protocol.horizons), protocol.horizons
    assert list(protocol.horizons) == sorted(set(protocol.horizons))
    for joint_set in protocol.joint_sets:
        assert not joint_set.names or len(joint_set.names) == len(joint_set.indices), joint_set.name


def test_published_horizon_labels():
    full = (80.0, 160.0, 320.0, 400.0, 560.0, 720.0, 880.0, 1000.0)
    for name in ("h36m", "cmu-li", "amass"):
        assert protocols.get(name).horizon_labels_ms() == full, name
        assert protocols.get(name).horizon_labels_ms(10) == full[:4], name  # short term reaches 400 ms
    assert protocols.get("cmu60").horizon_labels_ms() == pytest.approx((100, 200, 300, 400))
    assert protocols.get("cmu60").cumulative and not protocols.get("h36m").cumulative


def test_cmu_li_records_the_real_spacing_beside_the_labels():
    cmu_li = protocols.get("cmu-li")
    assert cmu_li.label_ms_per_frame == 40.0  # the tables' labels
    assert cmu_li.real_ms_per_frame == pytest.approx(1000 / 60)  # 120 fps files, every 2nd frame
    assert cmu_li.horizon_real_ms()[-1] == pytest.approx(25 * 1000 / 60)  # "1000 ms" is 417 ms
    assert protocols.get("h36m").horizon_real_ms() == protocols.get("h36m").horizon_labels_ms()
    assert protocols.get("amass").horizon_real_ms() is None


def test_frame_rate_handling():
    assert protocols.get("h36m").frame_step_for() == 2
    assert protocols.get("cmu-li").frame_step_for() == 2
    amass = protocols.get("amass")  # step = fps // 25: not an exact resampling to 25 fps
    assert [amass.frame_step_for(fps) for fps in (120, 60, 100, 250)] == [4, 2, 4, 10]
    with pytest.raises(ValueError):
        amass.frame_step_for()


def test_h36m_splits():
    default, martinez = protocols.get("h36m").splits
    assert default.train == ("S1", "S6", "S7", "S8", "S9") and default.validation == ("S11",)
    assert default.test == ("S5",)
    assert martinez.train == default.train + ("S11",) and martinez.test == ("S5",)


def test_cmu60_is_prepares_default():
    from motionpred.dataset import PROTOCOL_EVAL_STRIDE, PrepareConfig

    cmu60, cfg = protocols.get("cmu60"), PrepareConfig()
    assert (cmu60.fps, cmu60.src_len, cmu60.tgt_len) == (cfg.fps, cfg.src_len, cfg.tgt_len)
    assert tuple(k + 1 for k in cmu60.horizons) == (6, 12, 18, 24)
    assert str(PROTOCOL_EVAL_STRIDE) in cmu60.window_rules[0].description


def test_protocols_import_only_below_them():
    """Imports point down the chain: a protocol is plain data over rotations and skeletons; the
    modules that read files (dataset) and score (evaluate) import it, never the reverse."""
    allowed = {"motionpred.errors", "motionpred.rotations", "motionpred.skeleton", "motionpred.protocols"}
    package = Path(protocols.__file__).parent
    for path in package.rglob("*.py"):
        for line in path.read_text(encoding="utf-8").splitlines():
            words = line.split()
            if words[:1] in (["from"], ["import"]) and len(words) > 1 and words[1].startswith("motionpred"):
                module = words[1] + ("." + words[3].rstrip(",") if words[1] == "motionpred" else "")
                assert any(module == a or module.startswith(a + ".") for a in allowed), (path.name, line)


# --- H3.6M window rules -----------------------------------------------------------------------

def test_h36m_downsampled_lengths():
    for action, (rows1, rows2) in H36M_RAW_ROWS.items():
        assert (windows.downsampled_length(rows1, 2), windows.downsampled_length(rows2, 2)) == \
            H36M_REFERENCE[action][0], action


@pytest.mark.parametrize("action", sorted(H36M_REFERENCE))
def test_h36m_srnn_draws_match_reference(action):
    (t1, t2), sub1, sub2 = H36M_REFERENCE[action]
    assert windows.h36m_draws(t1, t2) == (list(sub1), list(sub2))


@pytest.mark.parametrize("src_len", [50, 10])
def test_h36m_srnn_windows_both_orders(src_len):
    (t1, t2), sub1, sub2 = H36M_REFERENCE["walking"]
    grouped = windows.h36m_srnn_windows(t1, t2, src_len)
    assert grouped == [(1, s + 50 - src_len) for s in sub1] + [(2, s + 50 - src_len) for s in sub2]
    martinez = windows.h36m_srnn_windows(t1, t2, src_len, order="interleaved")
    assert [sub for sub, _ in martinez] == [1, 2] * 4
    assert sorted(martinez) == sorted(grouped)  # the same windows, so the same mean
    # §5: walking window 0 observes frames ...1136 and predicts 1137...
    assert grouped[0][1] + src_len == 1137
    with pytest.raises(MotionpredError):
        windows.h36m_srnn_windows(t1, t2, src_len, order="sorted")


@pytest.mark.parametrize("action", sorted(H36M_REFERENCE))
def test_h36m_256_begins_with_the_srnn_windows(action):
    (t1, t2), _, _ = H36M_REFERENCE[action]
    many = windows.h36m_256_windows(t1, t2, 50)
    assert len(many) == 256
    first, second = many[:128], many[128:]
    assert {sub for sub, _ in first} == {1} and {sub for sub, _ in second} == {2}
    assert first[:4] + second[:4] == windows.h36m_srnn_windows(t1, t2, 50)
    for subaction, frames in ((1, t1), (2, t2)):  # every draw within [16, T - 150)
        starts = [s for sub, s in many if sub == subaction]
        assert min(starts) >= 16 and max(starts) < frames - 150


def test_h36m_too_short_file_names_its_length():
    with pytest.raises(MotionpredError, match="T = 160"):
        windows.h36m_draws(1000, 160)


def test_h36m_all_rules():
    (t1, t2), _, _ = H36M_REFERENCE["walking"]
    pgbig = windows.h36m_all_windows(t1, t2, LTD_SRC, LONG_TGT)
    assert len(pgbig) == (t1 - 35 + 1) + (t2 - 35 + 1)
    assert [s for sub, s in pgbig if sub == 1] == list(range(t1 - 35 + 1))
    assert max(s for sub, s in pgbig if sub == 2) + LTD_SRC + LONG_TGT == t2  # the last window ends at T
    msrgcn = windows.h36m_all_windows(t1, t2, LTD_SRC, LONG_TGT, variant="msrgcn")
    assert [s for sub, s in msrgcn if sub == 2] == list(range(t2 - 100))
    assert len(pgbig) - len(msrgcn) == 2 * 66  # MSR-GCN drops the last 65 + 1 starts of each subsequence
    assert windows.strided_starts(200, 10, 25, stride=2) == list(range(0, 166, 2))
    with pytest.raises(MotionpredError):
        windows.h36m_all_windows(t1, t2, LTD_SRC, LONG_TGT, variant="every")


# --- CMU window rules -------------------------------------------------------------------------

@pytest.mark.parametrize("action", sorted(CMU_REFERENCE))
def test_cmu_reference_values(action):
    rows, frames, draws, all_count = CMU_REFERENCE[action]
    assert windows.downsampled_length(rows, 2) == frames
    assert windows.cmu_draws(frames) == list(draws)
    ltd = windows.cmu_ltd_windows({action: frames}, LTD_SRC)
    assert ltd == [(action, idx + 40) for idx in draws]  # window [idx + 40, idx + 75)
    assert len(windows.cmu_all_windows({action: frames}, LTD_SRC, LONG_TGT)) == all_count


def test_cmu_windows_keep_file_order_and_fit():
    lengths = {action: ref[1] for action, ref in CMU_REFERENCE.items()}
    ltd = windows.cmu_ltd_windows(lengths, LTD_SRC)
    assert len(ltd) == 8 * len(lengths)
    assert [name for name, _ in ltd[::8]] == list(lengths)
    assert all(0 <= start and start + LTD_SRC + LONG_TGT <= lengths[name] for name, start in ltd)


def _rows(path: Path) -> int:
    with open(path, encoding="utf-8") as f:
        return sum(1 for line in f if line.strip())


def test_cmu_reference_values_from_the_real_files(cmu_expmap_dir):
    """§5's values from the test files present: T from each file's row count, every 2nd row kept."""
    step = protocols.get("cmu-li").frame_step_for()
    checked = []
    for action, (rows, frames, draws, all_count) in CMU_REFERENCE.items():
        path = cmu_expmap_dir / "test" / action / f"{action}_1.txt"
        if not path.exists():
            continue
        found_rows = _rows(path)
        assert found_rows == rows, f"{path}: {found_rows} rows, §5 says {rows}"
        length = windows.downsampled_length(found_rows, step)
        assert length == frames, path
        assert windows.cmu_draws(length) == list(draws), path
        assert len(windows.cmu_all_windows({action: length}, LTD_SRC, LONG_TGT)) == all_count, path
        checked.append(action)
    if not checked:
        pytest.skip(f"none of §5's CMU test files is in {cmu_expmap_dir / 'test'}")


# --- the command ------------------------------------------------------------------------------

def test_cli_lists_protocols(capsys):
    assert cli.main(["protocols"]) == 0
    out = capsys.readouterr().out
    lines = out.strip().splitlines()
    assert lines[0].startswith("| protocol") and len(lines) == 2 + len(protocols.names()), out
    for name in protocols.names():
        assert any(line.startswith(f"| {name} ") for line in lines), name
    assert "60 (tables: 25)" in out and "80, 160, 320, 400, 560, 720, 880, 1000" in out
    assert "srnn8" in out and "mpjpe (mm)" in out


def test_cli_describes_one_protocol(capsys):
    assert cli.main(["protocols", "h36m"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("h36m: ")
    for text in ("S1, S6, S7, S8, S9", "S11", "S5", "Martinez", "h36m_srnn_windows", "256", "msrgcn",
                 "mpjpe (mm)", "euler_l2 (rad)", "80, 160, 320, 400, 560, 720, 880, 1000"):
        assert text in out, text
    assert cli.main(["protocols", "cmu-li"]) == 0
    out = capsys.readouterr().out
    assert "really 33, 67, 133, 167, 233, 300, 367, 417 ms" in out, out


def test_cli_unknown_protocol_is_one_line(capsys):
    assert cli.main(["protocols", "h3.6m"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "unknown protocol 'h3.6m'" in lines[0] and "cmu-li" in lines[0], captured.err
