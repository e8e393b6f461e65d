"""scripts/window_failures.py: the causes it gives a failed window (hand-made masks), and its
command on a short rotating preset."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "window_failures.py"
_spec = importlib.util.spec_from_file_location("window_failures", SCRIPT)
wf = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(wf)


def _masks(h=40, w=60):
    return np.zeros((h, w), dtype=bool), np.zeros((h, w), dtype=bool)


def test_found_objects_and_no_false_alarm_have_no_fault():
    mask, score = _masks()
    assert wf.window_faults([(10, 10, 20, 20)], [(12, 12, 18, 18)], mask, score, 0) == []


def test_a_missed_object_at_the_edge_is_a_border_fault():
    mask, score = _masks()
    for box in [(0, 10, 8, 20), (10, 0, 20, 8), (30, 10, 39, 20), (10, 50, 20, 59)]:
        faults = wf.window_faults([box], [], mask, score, 0)
        assert [c for c, _ in faults] == ["border"], box
    # one pixel in from every edge is inside
    faults = wf.window_faults([(1, 1, 38, 58)], [], mask, score, 0)
    assert [c for c, _ in faults] == ["inside, no mask"]


def test_a_missed_object_inside_with_and_without_mask():
    mask, score = _masks()
    score[12:16, 12:16] = True
    faults = wf.window_faults([(10, 10, 20, 20)], [(30, 40, 35, 50)], mask, score, 1)
    assert [c for c, _ in faults] == ["inside, no mask", "false alarm"]
    assert "mask 0 score 16" in faults[0][1]
    mask[12:16, 12:16] = True
    faults = wf.window_faults([(10, 10, 20, 20)], [], mask, score, 0)
    assert [c for c, _ in faults] == ["inside, mask"]
    assert "mask 16 score 16" in faults[0][1]


def test_command_on_a_short_rotating_preset():
    p = subprocess.run([sys.executable, str(SCRIPT), "dynamic_1", "--seed", "7", "--duration",
                        "0.1", "--list"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    line = [v for v in p.stdout.splitlines() if v.startswith("dynamic_1 (rotating)")]
    assert len(line) == 1, p.stdout
    m = re.search(r"(\d+) windows, (\d+) failed", line[0])
    assert m and int(m.group(1)) == 5 and int(m.group(2)) <= 5, line[0]
