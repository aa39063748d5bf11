"""The command line at the edges: signals, environment flags, unreadable case files, closed streams.

Contract (issue of the extremes): one line on standard error, a documented exit status,
standard output only for the result, and an interrupted evolution keeps its last state.
"""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import siloheap as sh

from .conftest import TABLE_CASE

#: A run that takes a minute or more to settle (501² nodes), long enough to be interrupted.
SQUARE = """
[silo]
shape = "rectangle"
size = [1.0, 1.0]
[[source]]
kind = "ball"
center = [0.5, 0.5]
radius = 0.1
intensity = 1.0
[grid]
h = 0.002
"""


def _cli(*args, env=None, **kwargs):
    environment = {**os.environ, **(env or {})}
    return subprocess.run(
        [sys.executable, "-m", "siloheap.interfaces.cli", *map(str, args)],
        capture_output=True, text=True, env=environment, timeout=120, **kwargs,
    )  # fmt: skip


@pytest.mark.parametrize("name", ["SIGTERM", "SIGHUP"])
def test_term_and_hup_stop_an_evolution_like_ctrl_c(tmp_path, name):
    """SIGTERM/SIGHUP during `evolve --checkpoint`: one line, status 128 + signal, a checkpoint.

    The checkpoint then resumes the run: its mass balance Σ|cell|(u + v) = poured holds to
    round-off (docs/method.md §5).
    """
    case = tmp_path / "case.toml"
    case.write_text(SQUARE)
    state = tmp_path / "state.npz"
    proc = subprocess.Popen(
        [sys.executable, "-m", "siloheap.interfaces.cli", "evolve", str(case), "--checkpoint", str(state),
         "--checkpoint-every", "0.2"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while not state.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)  # the loop has run and written its first checkpoint: the signal falls inside it
    proc.send_signal(getattr(signal, name))
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + getattr(signal, name)
    assert err.strip().count("\n") == 0 and f"interrupted by {name}" in err and str(state) in err
    assert out == ""
    evolution = sh.Evolution(sh.load_case(case))
    resumed = evolution.resume(state)
    assert resumed.t > 0
    mass = evolution.mass(resumed)
    assert abs(mass - resumed.poured) <= 1e-12 * resumed.poured


@pytest.mark.parametrize("value, traceback", [("0", False), ("false", False), ("1", True), ("yes", True)])
def test_debug_flag_values(tmp_path, value, traceback):
    """SILOHEAP_DEBUG=0 and =false keep the one-line internal error; 1 and yes show the traceback."""
    result = _cli("similarity", tmp_path / "missing.toml", env={"SILOHEAP_DEBUG": value})
    assert result.returncode == 2  # bad input is never a traceback, whatever the flag
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    # An internal error: a command that divides by zero, run through main.
    code = (
        "import sys, siloheap as sh\n"
        "from siloheap.interfaces import cli\n"
        "cli.COMMANDS['check'] = lambda args: 1 / 0\n"
        "sys.exit(cli.main(['check', 'x']))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            env={**os.environ, "SILOHEAP_DEBUG": value})
    assert ("Traceback" in result.stderr) is traceback
    if not traceback:
        assert result.returncode == 70 and result.stderr.count("\n") == 1


def test_a_debug_flag_that_is_neither_on_nor_off_is_refused(tmp_path):
    case = tmp_path / "case.toml"
    case.write_text(TABLE_CASE)
    result = _cli("check", case, env={"SILOHEAP_DEBUG": "maybe"})
    assert result.returncode == 2 and "SILOHEAP_DEBUG" in result.stderr and result.stderr.count("\n") == 1


def test_memory_check_flag_zero_keeps_the_check(monkeypatch):
    """SILOHEAP_NO_MEMORY_CHECK=0 is off: a grid of 10¹⁶ nodes is still refused, naming grid.h."""
    from siloheap.discretisations.grid import Grid

    monkeypatch.setenv("SILOHEAP_NO_MEMORY_CHECK", "0")
    with pytest.raises(sh.CaseError, match="grid.h"):
        Grid(sh.Rectangle((1.0, 1.0)), 1e-8)


@pytest.mark.parametrize("kind", ["fifo", "directory", "large", "deep"])
def test_case_files_that_cannot_be_cases_are_refused_before_reading(tmp_path, kind):
    """A FIFO with no writer, a directory, a file over MAX_CASE_BYTES, TOML nested 1000 deep: one line, 2."""
    path = tmp_path / "case.toml"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "directory":
        path.mkdir()
    elif kind == "large":
        path.write_text("# " + "x" * (2**20 + 10) + "\n" + TABLE_CASE)
    else:
        path.write_text("a = " + "[" * 1000 + "]" * 1000 + "\n")
    result = _cli("check", path)
    assert result.returncode == 2 and result.stderr.count("\n") == 1
    assert result.stdout == ""


def test_device_files_are_refused():
    """/dev/zero is not a regular file: refused at once instead of read until memory runs out."""
    result = _cli("check", "/dev/zero")
    assert result.returncode == 2 and "not a regular file" in result.stderr


def test_errors_never_go_to_standard_output_when_standard_error_is_closed(tmp_path):
    """With stderr closed, a bad case prints nothing on stdout (stdout is for results only)."""
    result = subprocess.run(
        [sys.executable, "-m", "siloheap.interfaces.cli", "check", str(tmp_path / "missing.toml")],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, timeout=60,
        preexec_fn=lambda: os.close(2),
    )  # fmt: skip
    assert result.returncode == 2 and result.stdout == ""


def test_an_ascii_terminal_gets_escaped_names(tmp_path):
    """PYTHONIOENCODING=ascii and a non-ASCII case path: the summary is written, escaped, exit 0."""
    case = tmp_path / "silo_é.toml"
    case.write_text(TABLE_CASE)
    result = _cli("check", case, env={"PYTHONIOENCODING": "ascii"})
    assert result.returncode == 0 and "valid" in result.stdout
    assert np.isclose(float(result.stdout.split("area")[1].split()[0]), 1.0)
