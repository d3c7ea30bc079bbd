"""benchmarks/standard.py's report: rendered from its committed JSON alone, and naming how the
published rows' checkpoints were chosen."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import standard  # noqa: E402


def test_the_committed_report_renders_from_its_json_byte_for_byte():
    result = json.loads((ROOT / "docs" / "standard.json").read_text(encoding="utf-8"))
    assert standard.markdown(result) == (ROOT / "docs" / "standard.md").read_text(encoding="utf-8")


def test_the_report_says_which_published_rows_chose_their_checkpoint_on_test_windows():
    text = (ROOT / "docs" / "standard.md").read_text(encoding="utf-8")
    assert "PGBIG (CVPR 2022): chosen on the test windows" in text
    assert "could not be checked" not in text


def test_render_writes_the_report_from_a_json_and_rejects_a_broken_one(tmp_path):
    out = tmp_path / "std.md"
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "standard.py"), "--render",
                           str(ROOT / "docs" / "standard.json"), "--out", str(out)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert out.read_text(encoding="utf-8") == (ROOT / "docs" / "standard.md").read_text(encoding="utf-8")
    broken = tmp_path / "broken.json"
    broken.write_text('{"protocol": "cmu-li"}', encoding="utf-8")
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "standard.py"), "--render", str(broken),
                           "--out", str(tmp_path / "x.md")], capture_output=True, text=True)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1 and "broken.json" in done.stderr
    assert not (tmp_path / "x.md").exists()
