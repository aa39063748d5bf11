"""The progress line of ``siloheap evolve`` estimates when the run ends, from the spread's decay.

Near the similarity state the spread decays like e^{−λt} (docs/stability.md), so a
log-linear fit reaches tol at t + (log s − log tol)/λ: exact for an exponential, and for
the paper's 1D case (f = 0.1 on [0.45, 0.55], tol = 1e-5, h = 0.01) within a few per cent
of the time the run really stops, from half-way on.
"""

import json
import math

import numpy as np
import pytest

import siloheap as sh
import siloheap.interfaces.progress as progress
from siloheap.evolution.loop import Evolution
from siloheap.interfaces.progress import EstimatingProgressBar, estimate_end
from siloheap.problem.options import EvolutionOptions


def test_the_estimate_is_exact_for_an_exponential_decay():
    """s(t) = 0.5 e^{−0.3 t} reaches tol = 1e-3 at log(500)/0.3."""
    t = np.linspace(0.0, 10.0, 20)
    assert estimate_end(t, 0.5 * np.exp(-0.3 * t), 1e-3) == pytest.approx(math.log(500) / 0.3, rel=1e-12)


def test_no_estimate_while_the_spread_does_not_fall():
    """A growing or flat spread (the heap still spreading) gives no estimate; nor do two points."""
    t = np.linspace(0.0, 1.0, 10)
    assert estimate_end(t, np.exp(t), 1e-3) is None
    assert estimate_end(t, np.ones_like(t), 1e-3) is None
    assert estimate_end(t[:2], np.exp(-t[:2]), 1e-3) is None


class _Recording(EstimatingProgressBar):
    """The estimate at every step, as the line would show it."""

    def handle(self, evolution, state):
        super().handle(evolution, state)
        if self.bar is not None:
            _, times, spreads = zip(*self._history)
            self.estimates.append((state.t, estimate_end(times, spreads, self._tol)))


def test_the_estimate_finds_when_the_papers_1d_run_stops(monkeypatch):
    """The 1D case of Table 1 at h = 0.01: from half-way on, the estimated end is within 5 % of the
    time the run stops (measured: 38.98 at t = 19.7 for a stop at 39.10)."""
    monkeypatch.setattr(progress, "PROGRESS_INTERVAL", 0.0)
    options = EvolutionOptions(tol=1e-5)
    case = sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.45], [0.55], 0.1)], h=0.01, evolution=options)
    bar = _Recording(True)
    bar.estimates = []
    run = Evolution(case, options).run(trackers=[bar])
    assert run.converged
    late = [(t, end) for t, end in bar.estimates if t >= run.t / 2]
    assert late and all(end is not None and abs(end - run.t) < 0.05 * run.t for t, end in late)


# -- computations of parts: table1's rows, stability --scan's solves ----------------------


class _Clock:
    """time.monotonic replaced: each part takes the seconds it is given."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_the_time_left_is_exact_when_the_seconds_follow_the_work(monkeypatch):
    """Parts of work 1, 4, 16, 64 taking 0.5 s per unit: after each part the line says exactly the
    seconds the rest takes, (total − done) · 0.5; a warm-up part gives no estimate."""
    clock = _Clock()
    monkeypatch.setattr(progress.time, "monotonic", clock)
    for warmup in (0, 1):
        bar = progress.PartsProgress(True, "test", warmup=warmup)
        works, done, total = [1.0, 4.0, 16.0, 64.0], 0.0, 85.0
        bar(done, total, "start")
        for k, work in enumerate(works):
            clock.now += 0.5 * work
            done += work
            bar(done, total, f"part {k}")
            left = 0.5 * (total - done)
            if k < warmup:
                assert "s left" not in bar.bar.desc
            elif done < total:
                assert bar.bar.desc.endswith(f", about {left:.0f} s left")
        bar.close()
    assert progress.time_left(5.0, 85.0, 4.0, 2.0) == 40.0
    assert progress.time_left(1.0, 85.0, 0.0, 2.0) is None


def test_table1_reports_its_rows_by_their_node_steps():
    """table1 reports before its first row and after each, in units of h⁻²: the node-steps of its
    evolution (1/h nodes; Δt ∝ h, every rate of the Δt rule ∝ 1/h, docs/method.md §5.4). Checked on
    the rows themselves: the steps per unit of simulated time double when h halves (to O(h):
    measured 1.987 from h = 0.02 to 0.01)."""
    from siloheap.analyses.compare import table1, table1_work

    reports = []
    table = table1((0.02, 0.01), report=lambda done, total, what: reports.append((done, total, what)))
    assert [r[:2] for r in reports] == [(0.0, 12500.0), (2500.0, 12500.0), (12500.0, 12500.0)]
    assert table1_work(0.01) / table1_work(0.02) == 4.0
    coarse, fine = table["rows"]
    pace = (fine["steps"] / fine["t_stop"]) / (coarse["steps"] / coarse["t_stop"])
    assert pace == pytest.approx(2.0, rel=0.02)


def _normalised(text):
    import re

    return re.sub(r'"seconds": [0-9.e+-]+', '"seconds": S', text)


def test_table1_shows_its_progress_on_standard_error_only(capsys):
    """``table1 --progress``: the rows and an estimate of the time left on standard error; standard
    output is the JSON of ``--no-progress``, byte for byte but for the rows' seconds."""
    from siloheap.interfaces.cli import main

    hs = "0.02,0.01,0.005"
    assert main(["table1", "--h", hs, "--json", "--no-progress"]) == 0
    quiet = capsys.readouterr()
    assert main(["table1", "--h", hs, "--json", "--progress"]) == 0
    shown = capsys.readouterr()
    assert quiet.err == ""
    assert _normalised(shown.out) == _normalised(quiet.out)
    lines = shown.err.replace("\r", "\n")
    assert "table1: h = 0.01 done (row 2 of 3; next h = 0.005): 24 %, about" in lines
    assert "table1: h = 0.005 done (row 3 of 3): 100 %" in lines


def test_stability_scan_shows_its_progress(tmp_path, capsys):
    """``stability --scan --progress``: the state, then each of the 13 intensities and Brent's solves
    with the time left, on standard error; the JSON's rows and c* are those of the quiet run."""
    from siloheap.interfaces.cli import main

    path = tmp_path / "box.toml"
    path.write_text('[silo]\nshape = "interval"\nlength = 1.0\n[[source]]\nkind = "box"\nlower = [0.45]\n'
                    'upper = [0.55]\nintensity = 0.1\n[grid]\nh = 0.05\n')  # fmt: skip
    assert main(["stability", str(path), "--scan", "--json", "--no-progress"]) == 0
    quiet = capsys.readouterr()
    assert main(["stability", str(path), "--scan", "--json", "--progress"]) == 0
    shown = capsys.readouterr()
    assert quiet.err == ""
    a, b = json.loads(quiet.out), json.loads(shown.out)
    assert (a["rows"], a["c_star"]) == (b["rows"], b["c_star"])
    lines = shown.err.replace("\r", "\n").splitlines()
    assert any("the similarity state" in line for line in lines)
    solved = {line.split(": sigma")[0] for line in lines if ": c = " in line}
    assert len(solved) >= 13 + 1  # every intensity of the scan, and Brent's solves
    assert any("s left" in line for line in lines)
    assert any(line.startswith("stability --scan: c* = ") and "100 %" in line for line in lines)


def test_the_scan_counts_its_solves():
    """scan reports once the state is ready and after each eigenvalue solve; at the end done = total =
    the scan's intensities and Brent's solves."""
    from siloheap.stability.scan import scan

    case = sh.Case(silo=sh.Interval(1.0), source=[sh.Box([0.45], [0.55], 0.1)], h=0.05)
    reports = []
    table = scan(case, cs=np.geomspace(0.01, 1.0, 5), report=lambda *r: reports.append(r))
    done = [r[0] for r in reports]
    assert done[0] == 0 and done[1:6] == [1, 2, 3, 4, 5]
    assert all(b - a in (0, 1) for a, b in zip(done, done[1:]))
    assert reports[-1][0] == reports[-1][1] > 5 and table["c_star"] is not None
    assert all(r[0] <= r[1] for r in reports)
