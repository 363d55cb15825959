"""The README's main job stays true: the demo writes a .blend, a report and a picture."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.bpy

DEMO = Path(__file__).resolve().parents[1] / "scripts" / "demo.py"


def test_demo_writes_blend_report_and_png(tmp_path):
    proc = subprocess.run([sys.executable, str(DEMO), "--out", str(tmp_path), "--size", "160x90"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = [json.loads(x) for x in (tmp_path / "report.jsonl").read_text().splitlines()]
    assert {line["object"] for line in lines} >= {"Cube", "Sphere", "Torus", "Suzanne"}
    assert all({"op", "object", "time_s", "V", "E", "F", "euler"} <= set(line) for line in lines)
    baked = [line for line in lines if line["op"] == "bake_radiosity"]  # a small radiosity bake too
    assert {line["object"] for line in baked} == {"Cube", "Sphere", "Torus", "Suzanne"}
    assert all(line["residual"] <= 1e-4 and line["radiance_mean"] > 0 for line in baked)
    png = (tmp_path / "demo.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 1000
    assert (tmp_path / "demo.blend").stat().st_size > 10_000
