"""The real `workbench` in a pseudo-terminal of 80 × 24: it draws, quits on ctrl+q with status 0 and restores the
terminal (leaves the alternate screen, shows the cursor) — also while background work is still running."""

from __future__ import annotations

import os
import sys
import time

import pytest

pexpect = pytest.importorskip("pexpect")


def spawn(home, *args, cwd=None):
    env = dict(os.environ, WORKBENCH_HOME=str(home), TERM="xterm-256color", COLUMNS="80", LINES="24")
    return pexpect.spawn(sys.executable, ["-m", "workbench", *args], env=env, dimensions=(24, 80),
                         encoding="utf-8", codec_errors="replace", timeout=30, cwd=cwd)


def quit_and_check(child) -> str:
    child.sendcontrol("q")
    child.expect(pexpect.EOF, timeout=20)
    child.close()
    out = child.before
    assert child.exitstatus == 0, out[-2000:]
    assert "\x1b[?1049l" in out  # left the alternate screen: the shell's screen is back
    assert "\x1b[?25h" in out  # the cursor is visible again
    return out


def test_starts_draws_and_quits_cleanly(tmp_path):
    t0 = time.monotonic()
    child = spawn(tmp_path)
    child.expect("Assess")
    child.expect("Calibrate")
    child.expect("gripper")
    first_screen_s = time.monotonic() - t0
    print(f"first screen after {first_screen_s:.2f} s")
    quit_and_check(child)


def test_opens_a_file_and_quits_while_work_runs(tmp_path, shapes_dir):
    # the name as typed in its folder: a long temporary path (xdist's popen-gwN) is cut in the 80-column field
    child = spawn(tmp_path / "home", "plate.stl", cwd=shapes_dir)
    child.expect("plate.stl")
    child.expect("permeability|first use")  # a method's row, or the training dataset being built for the others
    out = quit_and_check(child)
    assert "Traceback" not in out
