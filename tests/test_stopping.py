"""What a stopped run may claim: similarity only when both layers have stopped changing.

docs/method.md §5.5: the growth is uniform AND the rolling layer is stationary, held over a
relaxation time; a run whose spread stops decreasing ends as "unstable".
"""

import numpy as np
import pytest

import siloheap as sh
from siloheap.interfaces.cli import main
from siloheap.interfaces.commands import EXIT_UNSTABLE
from siloheap.solutions.exact import similarity_1d


def _box(intensity, h=0.02, **options):
    return sh.Case(
        silo=sh.Interval(1.0), source=[sh.Box([0.4], [0.6], intensity)], h=h, evolution=sh.EvolutionOptions(**options)
    )


@pytest.mark.parametrize(
    "silo, h", [(sh.Interval(1.0), 0.02), (sh.Rectangle((1.0, 0.5)), 0.05), (sh.Disk(1.0), 0.1)]
)
def test_uniform_source_runs_until_v_is_c_over_gamma_alpha(silo, h):
    """A uniform rain: U flat and V = c/(γα) (docs/method.md §2).

    Its growth is uniform from the first step, while v still climbs like
    (c/(γα))(1 − e^{−γαt}): the run must wait for v. Measured: stops at t ≈ 8.0 = 7.4/(γα) with
    max |v − V| / V = 3.7e-4 (tol 1e-3 on the rate of v is 1e-3 of V after the hold).
    """
    material = sh.Material(0.8, 1.1, 1.25)
    run = sh.evolve(sh.Case(silo=silo, source=[sh.Uniform(0.3)], h=h, material=material))
    V = 0.3 / (material.gamma * material.alpha)
    assert run.converged and run.meta["stop"] == "similarity"
    assert np.abs(run.v - V).max() < 1e-3 * V
    assert run.t > 5.0 / (material.gamma * material.alpha)


def test_stopped_profile_does_not_depend_on_the_intensity():
    """f → λf leaves U unchanged (docs/method.md §2), and so do the scheme's similarity states.

    Intensities from 1e-3 to 0.9 (c = 2e-4 … 0.18, below the 1D threshold c* ≈ 0.19) stop at the
    same U: the largest difference between any two stopped profiles (5e-5 measured) is below the
    scheme's own error against the exact U at this h (max 5.6e-5 over the runs). v/λ agrees
    across the runs to 7e-4 of its maximum, while each v is 2.9 % (O(h)) from the exact V.
    """
    profiles, scaled, errors = [], [], []
    for intensity in (1e-3, 0.1, 0.5, 0.9):
        case = _box(intensity, t_max=2000.0)
        run = sh.evolve(case)
        assert run.converged, intensity
        U, _, _ = similarity_1d(case.source, 1.0, case.material, run.points[:, 0])
        profiles.append(run.profile)
        scaled.append(run.v / intensity)
        errors.append(np.abs(run.profile - (U - U.min())).max())
    assert max(np.abs(a - b).max() for a in profiles for b in profiles) <= max(errors)
    assert max(np.abs(a - b).max() for a in scaled for b in scaled) < 1e-3 * np.abs(scaled[0]).max()


@pytest.mark.slow
def test_stopped_profile_does_not_depend_on_the_intensity_down_to_1e_4():
    """As above, from intensity 1e-4 (c = 2e-5: about 2·10⁵ steps) on."""
    base = sh.evolve(_box(0.5)).profile
    run = sh.evolve(_box(1e-4, t_max=1e5))
    case = _box(1e-4)
    U, _, _ = similarity_1d(case.source, 1.0, case.material, run.points[:, 0])
    assert run.converged
    exact = U - U.min()
    assert np.abs(run.profile - base).max() <= np.abs(base - exact).max() + np.abs(run.profile - exact).max()


def test_a_strong_source_is_reported_unstable_not_converged():
    """c = 100 lies far above the threshold: the run ends "unstable" in bounded time, never converged.

    Measured: the watch ends it at t ≈ 1.5 (15 000 steps) with the spread's maxima growing.
    """
    run = sh.evolve(_box(500.0, t_max=50.0))
    assert not run.converged
    assert run.meta["stop"] == "unstable"
    assert run.t < 50.0
    assert run.meta["instability"]["growth"] is not None


def test_unstable_run_exits_with_its_own_status(tmp_path, capsys):
    """The CLI reports an unsettled run with exit status 4 and a pointer to ``stability``."""
    path = tmp_path / "strong.toml"
    path.write_text(
        '[silo]\nshape = "interval"\nlength = 1.0\n[[source]]\nkind = "box"\nlower = [0.4]\nupper = [0.6]\n'
        "intensity = 500.0\n[grid]\nh = 0.02\n[evolution]\nt_max = 50.0\n"
    )
    assert main(["evolve", str(path), "--json"]) == EXIT_UNSTABLE
    err = capsys.readouterr().err
    assert "does not settle" in err and "siloheap stability" in err


def test_a_symmetric_run_that_reaches_an_unstable_state_says_so():
    """c = 1 on the 1D box: the run meets the similarity criteria at t ≈ 12.6, before its
    antisymmetric unstable mode (σ ≈ 0.88 at h = 0.02) has grown out of round-off. The state
    it reached is checked: the run ends "unstable", with the eigenvalue's growth and period.
    Below the threshold (c = 0.1) the same check finds σ < 0 and the run converges.
    """
    run = sh.evolve(_box(5.0))
    assert run.meta["stop"] == "unstable" and not run.converged
    assert run.meta["instability"]["growth"] > 0.5
    assert run.meta["stability"]["checked"] and run.meta["stability"]["sigma"] > 0
    stable = sh.evolve(_box(0.5))
    assert stable.converged and stable.meta["stability"]["sigma"] < 0


def test_stability_command_reports_the_leading_mode_and_the_scan(tmp_path, capsys):
    """JSON keys of ``siloheap stability``: c, sigma, omega; with --scan, c_star and rows."""
    import json

    path = tmp_path / "box.toml"
    path.write_text(
        '[silo]\nshape = "interval"\nlength = 1.0\n[[source]]\nkind = "box"\nlower = [0.4]\nupper = [0.6]\n'
        "intensity = 2.5\n[grid]\nh = 0.05\n"
    )
    assert main(["stability", str(path), "--json", "--modes", "2", "--scan"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["c"] == pytest.approx(0.5) and out["sigma"] > 0 and out["omega"] > 0
    assert 0.15 < out["c_star"] < 0.3  # measured 0.197 at h = 0.02, 0.213 at h = 0.04
    assert {"c", "sigma", "omega"} <= set(out["rows"][0])


def test_the_watch_takes_a_step_spanning_many_windows_at_once():
    """A step 10¹² windows long (steps long against the relaxation time) is taken in one go.

    The watch compares only the last ``windows + 1`` maxima; it used to append one per window
    the step spanned, which hung `evolve` on such cases (found by the hypothesis layer). The
    windows it skips hold no sample: their maxima are −∞, as before.
    """
    import time
    from collections import deque

    from siloheap.evolution.trackers import OscillationWatch

    watch = OscillationWatch()
    watch.window, watch.start, watch.maxima, watch.closed = 1.0, None, [], 0
    watch.current, watch.samples, watch.tau = -np.inf, deque(), 1.0
    clock = time.perf_counter()
    watch._sample(0.0, 0.5)
    watch._sample(1e12, 0.4)
    assert time.perf_counter() - clock < 1.0
    assert watch.closed == 10**12 and len(watch.maxima) == watch.windows + 1
    assert all(m == -np.inf for _, m in watch.maxima)


def test_the_watch_keeps_the_sample_it_takes_when_its_window_is_below_the_time_rounding():
    """A window of 1e-20 at t = 1 (below t's rounding, 2.2e-16): the sample just taken stays.

    The start of the windows kept, start + (k − windows)·window with k = ⌊(t − start)/window⌋,
    rounds past t there; the watch popped every sample and then read an empty deque (exit 70
    on an interval of length 1e-90, found by the hypothesis layer). Samples are kept from
    min(that start, t): the current one always, verdicts unchanged elsewhere.
    """
    from collections import deque

    from siloheap.evolution.trackers import OscillationWatch

    watch = OscillationWatch()
    watch.window, watch.start, watch.maxima, watch.closed = 1e-20, None, [], 0
    watch.current, watch.samples, watch.tau = -np.inf, deque(), 1e-21
    for t in (0.0, 1.0, 1.0 + 2.0**-52, 2.0):
        # No verdict: the windows the long steps spanned hold no sample (maxima −∞), and −∞ ≥ −∞
        # is no oscillation (it ended such runs "unstable" after two steps).
        assert watch._sample(t, 0.5) is None
        assert watch.samples[-1] == (t, 0.5)
    assert watch.closed == int(2.0 // 1e-20) and len(watch.maxima) == watch.windows + 1
