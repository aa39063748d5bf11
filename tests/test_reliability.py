"""Never a traceback, never a lost result: every bad input and fault is one line and a status.

Exit statuses (README): 0 done, 1 numerical failure, 2 bad input, 3 I/O, 4 no similarity
state (unstable), 70 internal error, 130 interrupted.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import siloheap as sh
from siloheap.interfaces import cli
from siloheap.interfaces.cli import main

from .conftest import TABLE_CASE

#: The table case of conftest, on a coarser grid (every test here runs it end to end).
CASE = TABLE_CASE.replace("h = 0.025", "h = 0.05")

DISK_POINT = """
[silo]
shape = "disk"
radius = 1.0

[[source]]
kind = "point"
at = [{x}, 0.0]
mass = 1.0

[grid]
h = 0.1
"""


@pytest.fixture
def case_file(write_case):
    """conftest's write_case with this file's case as default, returning the path as a string."""

    def write(text=CASE, name="case.toml"):
        return str(write_case(text, name))

    return write


def _one_line_error(capsys, argv, status=2):
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert code == status, err
    assert err.count("\n") == 1 and err.startswith("siloheap: "), err
    return err


@pytest.fixture
def no_computation(monkeypatch):
    """Fail the test if a solver runs: the checks must come before any computation."""

    def refuse(*args, **kwargs):
        raise AssertionError("computed before checking the outputs")

    monkeypatch.setattr("siloheap.solutions.solve.similarity", refuse)
    monkeypatch.setattr("siloheap.evolution.loop.Evolution.run", refuse)


# 1. Output locations, checked before any computation.


@pytest.mark.parametrize(
    "command, option, target",
    [
        ("similarity", "--out", "{missing}/u.npz"),
        ("similarity", "--out", "{dir}"),
        ("similarity", "--out", "/proc/siloheap.npz"),
        ("similarity", "--plot", "/proc/siloheap.png"),
        ("similarity", "--plot", "{file}/u.png"),
        ("evolve", "--out", "/proc/siloheap.npz"),
        ("evolve", "--checkpoint", "/proc/state.npz"),
        ("evolve", "--checkpoint", "{missing}/state.npz"),
        ("evolve", "--out", "{case}"),
    ],
)
def test_bad_output_locations_are_refused_before_computing(
    capsys, case_file, tmp_path, no_computation, command, option, target
):
    case = case_file()
    if target == "{case}":
        Path(case).rename(tmp_path / "case.npz")
        case = str(tmp_path / "case.npz")
    path = target.format(missing=tmp_path / "nowhere", dir=tmp_path, file=case, case=case)
    if target == "{dir}":
        (tmp_path / "d.npz").mkdir()
        path = str(tmp_path / "d.npz")
    err = _one_line_error(capsys, [command, case, option, path])
    assert option in err


def test_out_may_not_overwrite_the_checkpoint_it_resumes(capsys, case_file, tmp_path, no_computation):
    state = tmp_path / "state.npz"
    state.write_bytes(b"")
    err = _one_line_error(capsys, ["evolve", case_file(), "--resume", state, "--out", state])
    assert "--resume checkpoint" in err


def _tiny_filesystem(tmp_path):
    """A 64 KiB tmpfs, where the machine lets the test mount one."""
    mount = tmp_path / "full"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mount)], capture_output=True)
    if done.returncode != 0:
        pytest.skip("cannot mount a small tmpfs here")
    return mount


def test_a_full_disk_leaves_no_partial_file_and_exits_3(capsys, case_file, tmp_path):
    mount = _tiny_filesystem(tmp_path)
    try:
        big = """
[silo]
shape = "interval"
length = 1.0
[[source]]
kind = "box"
lower = [0.45]
upper = [0.55]
intensity = 0.1
[grid]
h = 0.0001
"""
        err = _one_line_error(capsys, ["similarity", case_file(big), "--out", mount / "u.npz"], status=3)
        assert "No space left" in err
        assert list(mount.iterdir()) == []  # neither the file nor its temporary
    finally:
        subprocess.run(["umount", str(mount)])


# 2. What check accepts, the solvers run.


@pytest.mark.parametrize("x", [1.0, 0.9999])
def test_a_point_source_on_or_just_inside_a_curved_wall(capsys, case_file, x):
    """The mesh's polygon lies inside the disk: the point's mass goes to the nearest cell."""
    path = case_file(DISK_POINT.format(x=x))
    assert main(["check", path]) == 0
    for command in (["similarity", path, "--method", "fe"], ["similarity", path, "--method", "paper"]):
        assert main(command) == 0
    assert main(["evolve", path, "--max-steps", "20"]) == 0
    capsys.readouterr()


# 3. The parser: one line for every value.


@pytest.mark.parametrize(
    "old, new, key",
    [
        ("length = 1.0", 'length = "1"', "silo.length"),
        ("lower = [0.45]", 'lower = ["a"]', "source[0].lower[0]"),
        ("lower = [0.45]", "lower = [[0.45]]", "source[0].lower[0]"),
        ("lower = [0.45]", 'lower = "0.45"', "source[0].lower"),
        ('shape = "interval"', 'shape = ["interval"]', "silo.shape"),
        ('kind = "box"', 'kind = ["box"]', "source[0].kind"),
        ("intensity = 0.1", "intensity = " + "9" * 400, "source[0].intensity"),
        ("intensity = 0.1", "intensity = true", "source[0].intensity"),
        ("h = 0.05", "h = [0.05]", "grid.h"),
    ],
)
def test_parser_values_are_one_line_errors(capsys, case_file, old, new, key):
    err = _one_line_error(capsys, ["check", case_file(CASE.replace(old, new))])
    assert f" {key}:" in err


def test_a_file_that_is_not_utf8(capsys, tmp_path):
    path = tmp_path / "latin.toml"
    path.write_bytes(CASE.encode() + b"\ntitle = '\xe9t\xe9'\n")
    assert "UTF-8" in _one_line_error(capsys, ["check", path])


# 4. Checkpoints.


@pytest.mark.parametrize("content", [b"", b"PK\x03\x04 truncated", os.urandom(256)])
def test_unreadable_checkpoints_are_one_line(capsys, case_file, tmp_path, content):
    state = tmp_path / "state.npz"
    state.write_bytes(content)
    assert "checkpoint" in _one_line_error(capsys, ["evolve", case_file(), "--resume", state])


def test_a_checkpoint_without_its_time_is_one_line(capsys, case_file, tmp_path):
    import json

    state = tmp_path / "state.npz"
    assert main(["evolve", case_file(), "--checkpoint", state, "--max-steps", "5"]) == 0
    with np.load(state) as data:
        arrays = dict(data)
    meta = json.loads(str(arrays["meta"]))
    del meta["t"]
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(state, **arrays)
    capsys.readouterr()
    assert "'t'" in _one_line_error(capsys, ["evolve", case_file(), "--resume", state])


def test_a_run_continues_further_and_names_what_differs(capsys, case_file, tmp_path):
    state = tmp_path / "state.npz"
    assert main(["evolve", case_file(), "--checkpoint", state, "--max-steps", "5"]) == 0
    assert main(["evolve", case_file(), "--resume", state, "--max-steps", "9", "--checkpoint", state]) == 0
    assert main(["evolve", case_file(), "--resume", state, "--t-max", "2000"]) == 0
    capsys.readouterr()
    err = _one_line_error(capsys, ["evolve", case_file(), "--resume", state, "--safety", "0.3"])
    assert "evolution.safety differ" in err and "{" not in err


# 5. Memory.


@pytest.mark.parametrize(
    "text",
    [CASE.replace("h = 0.05", "h = 1e-9"), CASE.replace('"interval"\nlength = 1.0', '"rectangle"\nsize = [1, 1]')
     .replace("[0.45]", "[0.45, 0.45]").replace("[0.55]", "[0.55, 0.55]").replace("h = 0.05", "h = 1e-5")],
)
def test_grids_that_cannot_fit_are_refused(capsys, case_file, text):
    err = _one_line_error(capsys, ["evolve", case_file(text)])
    assert "grid.h: too fine" in err and "GiB" in err


# 6. Optional dependencies.


def test_missing_plotting_extra_is_named_before_computing(capsys, case_file, tmp_path, monkeypatch, no_computation):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "matplotlib" else real(name, *a))
    err = _one_line_error(capsys, ["similarity", case_file(), "--plot", tmp_path / "u.png"])
    assert "siloheap[plot]" in err


# 7. Options that used to be accepted silently.


@pytest.mark.parametrize(
    "extra, key",
    [
        ('snapshots = "12"', "evolution.snapshots"),
        ("snapshots = [2000.0]", "evolution.snapshots"),
        ("tol = true", "evolution.tol"),
    ],
)
def test_evolution_table_values(capsys, case_file, extra, key):
    err = _one_line_error(capsys, ["check", case_file(CASE + f"\n[evolution]\n{extra}\n")])
    assert f" {key}:" in err


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["evolve", "{case}", "--checkpoint-every", "5"], "--checkpoint-every"),
        (["similarity", "{case}", "--method", "exact", "--solver", "amg"], "--solver"),
        (["evolve", "{case}", "--snapshots", ""], "--snapshots"),
    ],
)
def test_options_that_mean_nothing_are_refused(capsys, case_file, argv, needle):
    code = main([a.format(case=case_file()) for a in argv])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and err.count("\n") == 1


# 8. Signals and pipes.


def test_ctrl_c_saves_the_checkpoint_and_exits_130(capsys, case_file, tmp_path, monkeypatch):
    from siloheap.evolution.trackers import Tracker

    class Interrupt(Tracker):
        def handle(self, evolution, state):
            if state.steps == 7:
                raise KeyboardInterrupt

    monkeypatch.setattr("siloheap.interfaces.progress.EstimatingProgressBar", lambda enabled=None: Interrupt())
    state = tmp_path / "state.npz"
    err = _one_line_error(capsys, ["evolve", case_file(), "--checkpoint", state], status=130)
    assert "interrupted" in err and str(state) in err
    evolution = sh.Evolution(sh.load_case(case_file()))
    assert evolution.resume(state).steps == 7


def test_a_closed_pipe_ends_quietly(case_file):
    command = f"{sys.executable} -m siloheap.interfaces.cli table1 --json --h 0.05 | head -c 10"
    done = subprocess.run(command, shell=True, capture_output=True, text=True)
    assert done.stderr == ""


# 9. File modes.


def test_files_follow_the_umask(case_file, tmp_path):
    out = tmp_path / "run.npz"
    argv = ["evolve", case_file(), "--out", str(out), "--max-steps", "3"]
    code = f"import os; os.umask(0o022); from siloheap.interfaces.cli import main; main({argv!r})"
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
    assert out.stat().st_mode & 0o777 == 0o644


def test_kill_9_leaves_no_temporary_file_after_the_next_write(tmp_path):
    """A writer killed in the middle of writing leaves its temporary file; the next write removes it."""
    target = tmp_path / "state.npz"
    writer = (
        "import numpy as np\nfrom siloheap.results import write_atomic\n"
        f"a = np.random.default_rng(0).random(4_000_000)\n"
        f"while True:\n    write_atomic({str(target)!r}, lambda tmp: np.save(open(tmp, 'wb'), a))\n"
    )
    leftovers = 0
    for k in range(5):
        proc = subprocess.Popen([sys.executable, "-c", writer])
        time.sleep(1.5 + 0.1 * k)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        leftovers += len(list(tmp_path.glob(".state.npz.siloheap-*")))
        from siloheap.results import write_atomic

        write_atomic(target, lambda tmp: np.save(open(tmp, "wb"), np.arange(3)))
        assert list(tmp_path.glob(".state.npz.siloheap-*")) == []
    assert np.load(target).tolist() == [0, 1, 2]


# 10. Functions with jumps in the exact 1D solution.


def test_a_function_with_an_undeclared_jump_matches_the_box():
    """f = 0.1 on |x − 1/2| < 0.05 given as a function, no breakpoints: the same c and U as the box."""
    function = sh.Function(lambda x: np.where(np.abs(x[:, 0] - 0.5) < 0.05, 0.1, 0.0))
    exact = sh.similarity(sh.Case(silo=sh.Interval(1.0), source=[function], h=0.01), "exact")
    box = sh.similarity(sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.45], [0.55], 0.1)], h=0.01), "exact")
    assert exact.c == pytest.approx(0.01, rel=1e-12)
    np.testing.assert_allclose(exact.U, box.U, atol=1e-12)
