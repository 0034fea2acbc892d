"""The ejection boost: its window, the crossover from the grid margins, the deviation path's
exact equivalence on the nominal plant, and the LTV lifting of the boosted loop."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from _control_standin import StandInModel

from softarm.control.closed_loop import plant_with_delay, realised_closed_loop
from softarm.control.eject_boost import BoostWindow, boost_crossover, boost_loops
from softarm.control.eject_boost_imc import DeviationBoost, deviation_loops
from softarm.control.feedback import FeedbackConfig, FeedbackController
from softarm.control.margins import grid_margins
from softarm.control.tuning import kappa_from_crossover
from softarm.ilc.lifted import DiscreteSISO, lifted_matrix
from softarm.ilc.ltv import ltv_lifted, ltv_response
from softarm.model.params import AXES

MODEL = StandInModel()
MASSES = [0.0, 0.1, 0.2, 0.3]
P_NOM = 1.1


def _fb(w: float) -> FeedbackConfig:
    ka, kb = kappa_from_crossover(MODEL, w)
    return FeedbackConfig(kappa_alpha=ka, kappa_beta=kb, dp_limit_bar=10.0)


def test_window_factor_ramps_holds_and_returns() -> None:
    win = BoostWindow(start=20, stop=35, ratio=1.8, ramp=3)
    f = win.factors(50)
    assert np.all(f[:17] == 1.0) and np.all(f[35:] == 1.0)
    assert np.all(f[20:32] == pytest.approx(1.8))
    assert np.all(np.diff(f[16:21]) > 0.0) and np.all(np.diff(f[31:36]) < 0.0)
    assert np.all((f >= 1.0) & (f <= 1.8))


@pytest.mark.parametrize(
    ("kw", "word"), [({"ratio": 0.9}, "ratio"), ({"ramp": 0}, "ramp"), ({"stop": 21}, "window")]
)
def test_window_refuses_bad_settings(kw: dict[str, float], word: str) -> None:
    args = {"start": 20, "stop": 35, "ratio": 1.5, "ramp": 3, **kw}
    with pytest.raises(ValueError, match=word):
        BoostWindow(**args)  # type: ignore[arg-type]


def _boost(delay: int) -> float:
    return boost_crossover(
        MODEL,
        _fb(10.0),
        10.0,
        phase_margin_deg=45.0,
        gain_margin_db=6.0,
        masses_kg=MASSES,
        delay_samples=delay,
        crossover_max_rad_s=60.0,
    )


def test_boost_crossover_is_the_margin_edge_and_falls_with_delay() -> None:
    w1, w2 = _boost(1), _boost(2)
    assert 10.0 < w2 < w1
    stable, pm, gm = grid_margins(MODEL, _fb(w1), MASSES, 1)
    assert stable and pm >= 45.0 - 1e-3 and gm >= 6.0 - 1e-3
    _, pm_hi, gm_hi = grid_margins(MODEL, _fb(1.02 * w1), MASSES, 1)
    assert pm_hi < 45.0 or gm_hi < 6.0  # just above the edge a margin is lost
    # every frozen loop on the ramp (κ between the base and the boost) keeps the margins
    for w in (12.0, 0.5 * (10.0 + w1)):
        ok, pm_w, gm_w = grid_margins(MODEL, _fb(w), MASSES, 1)
        assert ok and pm_w >= pm and gm_w >= gm


def test_boost_never_below_the_cycle_crossover() -> None:
    assert boost_crossover(
        MODEL,
        _fb(10.0),
        10.0,
        phase_margin_deg=89.0,
        gain_margin_db=39.0,
        masses_kg=MASSES,
        delay_samples=3,
        crossover_max_rad_s=60.0,
    ) == pytest.approx(10.0)


def _simulate(
    controller: object,
    n: int,
    r: np.ndarray,
    du: np.ndarray,
    window: BoostWindow | None,
    delay: int = 0,
) -> np.ndarray:
    """Linear ZOH plant of the stand-in at (P_NOM, 0 kg), ``delay`` samples, axis alpha."""
    Ap, Bp, Cp = plant_with_delay(MODEL, "alpha", P_NOM, 0.0, 0.02, delay)
    x = np.zeros(Ap.shape[0])
    state = controller.initial_state()  # type: ignore[attr-defined]
    y = np.empty(n)
    for k in range(n):
        y[k] = float(Cp[0] @ x)
        if window is not None and hasattr(controller, "k"):
            controller.k = k  # type: ignore[attr-defined]
        elif window is not None:
            base = _fb(10.0)
            f = window.factor(k)
            controller.config = replace(  # type: ignore[attr-defined]
                base, kappa_alpha=base.kappa_alpha * f, kappa_beta=base.kappa_beta * f
            )
        state, dp, _ = controller.step(state, (r[k], 0.0), (y[k], 0.0), P_NOM, 0.0)  # type: ignore[attr-defined]
        x = Ap @ x + Bp[:, 0] * (dp[0] + du[k])
    return y


def test_deviation_path_keeps_the_nominal_reference_response_and_rejects_faster() -> None:
    n, win = 120, BoostWindow(start=40, stop=90, ratio=1.8, ramp=3)
    fb = _fb(10.0)
    nominal = {a: realised_closed_loop(MODEL, fb, a, P_NOM, 0.0, 0) for a in AXES}
    k = np.arange(n)
    r = np.radians(5.0) * np.sin(2 * np.pi * k / 60.0) * (k > 5)  # moves through the window
    zero = np.zeros(n)
    y_base = _simulate(FeedbackController(MODEL, fb), n, r, zero, None)
    y_dev = _simulate(DeviationBoost(FeedbackController(MODEL, fb), win, nominal), n, r, zero, win)
    y_loop = _simulate(FeedbackController(MODEL, fb), n, r, zero, win)
    # the plant is the nominal model: the deviation path leaves r -> y exactly as it was
    assert np.max(np.abs(y_dev - y_base)) < 1e-9
    assert np.max(np.abs(y_loop - y_base)) > 1e-3  # the loop path does not
    # an input disturbance (0.2 bar step at sample 50, inside the window): faster rejection
    du = np.where(k >= 50, 0.2, 0.0)
    e_base = _simulate(FeedbackController(MODEL, fb), n, r, du, None) - y_base
    e_dev = _simulate(DeviationBoost(FeedbackController(MODEL, fb), win, nominal), n, r, du, win)
    e_dev = e_dev - y_base
    # the first sample after the step is the same for any causal feedback (the release floor)
    assert e_dev[51] == pytest.approx(e_base[51], rel=1e-9)
    # superposition: the deviation path rejects a disturbance exactly as the boosted loop does
    e_loop = _simulate(FeedbackController(MODEL, fb), n, r, du, win) - y_loop
    assert np.max(np.abs(e_dev - e_loop)) < 1e-9
    # ... which is less than the base loop (the cancelled mechanical modes, excited by an input
    # disturbance, are not damped by any κ: 0.85 of the error energy on the stand-in at r = 1.8)
    ratio = float(np.sum(e_dev[50:90] ** 2) / np.sum(e_base[50:90] ** 2))
    assert ratio < 0.95


def test_ltv_lifting_of_the_window_without_boost_is_the_toeplitz_one() -> None:
    fb, n = _fb(10.0), 60
    win = BoostWindow(start=20, stop=40, ratio=1.0, ramp=3)
    P = ltv_lifted(boost_loops(MODEL, fb, win, "beta", P_NOM, 0.2, n, 1))
    cl = realised_closed_loop(MODEL, fb, "beta", P_NOM, 0.2, 1)
    lti = lifted_matrix(DiscreteSISO(cl.A, cl.B, cl.C, 0.0, cl.dt_s), n)
    assert np.max(np.abs(P - lti)) < 1e-12
    boosted = ltv_lifted(boost_loops(MODEL, fb, replace(win, ratio=1.8), "beta", P_NOM, 0.2, n, 1))
    assert np.max(np.abs(boosted[:17, :17] - lti[:17, :17])) < 1e-12  # before the ramp
    assert np.max(np.abs(boosted[25:40, 25:40] - lti[25:40, 25:40])) > 1e-3


def test_deviation_loops_are_the_controller_run_on_a_linear_plant() -> None:
    n, win = 100, BoostWindow(start=30, stop=70, ratio=1.8, ramp=3)
    fb = _fb(10.0)
    nominal = {a: realised_closed_loop(MODEL, fb, a, P_NOM, 0.0, 0) for a in AXES}
    k = np.arange(n)
    r = np.radians(4.0) * np.sin(2 * np.pi * k / 50.0)
    for delay in (0, 1):  # the prediction exact, and one sample of latency it does not know
        sim = _simulate(
            DeviationBoost(FeedbackController(MODEL, fb), win, nominal),
            n,
            r,
            np.zeros(n),
            win,
            delay,
        )
        loops = deviation_loops(MODEL, fb, win, nominal["alpha"], "alpha", P_NOM, 0.0, n, delay)
        lin = ltv_response(loops, r)  # y_1 .. y_N
        assert np.max(np.abs(lin[:-1] - sim[1:])) < 1e-10
    lifted = ltv_lifted(deviation_loops(MODEL, fb, win, nominal["alpha"], "alpha", P_NOM, 0.0, n))
    lti = lifted_matrix(DiscreteSISO(*(getattr(nominal["alpha"], x) for x in "ABC"), 0.0, 0.02), n)
    assert np.max(np.abs(lifted - lti)) < 1e-10  # on the nominal plant: the nominal map


def test_configured_boost_scales_the_policys_gain_only_in_its_window() -> None:
    from softarm.config import load_stack_config
    from softarm.control.trajectories import Phase, Trajectory
    from softarm.tasks.eject_boost import LoopBoost, make_boost
    from softarm.tasks.tracking import TrackingPolicy

    n = 60
    phases = (Phase("carry", 1, 20), Phase("place_dwell", 20, 27), Phase("release", 30, 37))
    z = np.zeros(n)
    traj = Trajectory(0.02, z, z, np.full(n, P_NOM), z, phases)
    assert make_boost(load_stack_config(None, []), MODEL, _fb(10.0), traj) is None  # default
    cfg = load_stack_config(None, ["control.eject_boost=grid_margins"])
    fb = _fb(10.0)
    for path, kind in (("loop", LoopBoost), ("deviation", DeviationBoost)):
        c = load_stack_config(
            None, ["control.eject_boost=grid_margins", f"control.eject_boost_path={path}"]
        )
        boost = make_boost(c, MODEL, fb, traj)
        assert boost is not None and boost.window.start == 20 and boost.window.stop == 37
        assert boost.window.ratio > 1.0
        policy = TrackingPolicy(MODEL, fb, traj)
        ctrl = boost.install(policy.controller)
        assert isinstance(boost if kind is LoopBoost else ctrl, kind)
    boost = make_boost(cfg, MODEL, fb, traj)
    assert boost is not None
    # the loop path's κ per sample: the base outside, the boost inside
    loop = LoopBoost(fb, boost.window)
    policy = TrackingPolicy(MODEL, fb, traj)
    kappas = []
    for k in (5, 24, 45):
        loop.at_step(policy.controller, k)
        kappas.append(policy.controller.config.kappa_alpha)
    assert kappas[0] == pytest.approx(fb.kappa_alpha) == kappas[2]
    assert kappas[1] == pytest.approx(fb.kappa_alpha * boost.window.ratio)


def test_joint_certificate_includes_the_boosted_loop_and_gates_on_it() -> None:
    """The pipeline's joint certificate: unchanged without the boost; with it, the law's
    certificate against the boosted LTV loop is recorded and ``converges`` is the conjunction
    (the refusal gate must not pass a law certified only for the loop without the boost)."""
    from softarm.config import load_stack_config
    from softarm.control.trajectories import Phase, Trajectory
    from softarm.ilc.driver import AxisProblem
    from softarm.ilc.norm_optimal import NormOptimalILC
    from softarm.tasks import learning as lt
    from softarm.tasks.eject_boost_cert import boost_certificate, with_boost_certificate

    n = 60
    phases = (Phase("carry", 1, 20), Phase("place_dwell", 20, 27), Phase("release", 30, 37))
    z = np.zeros(n)
    traj = Trajectory(0.02, z, z, np.full(n, P_NOM), z, phases)
    fb = _fb(10.0)
    base = load_stack_config(None, [])
    weights = lt.make_weights(n, fb.dt_s, base.learning)
    nominal = lt.nominal_systems(MODEL, fb)
    axes = {
        a: AxisProblem(np.zeros(n), NormOptimalILC.from_system(nominal[a], weights)) for a in AXES
    }
    cert = {"converges": True, "spectral_radius": 0.5}
    assert with_boost_certificate(base, MODEL, fb, traj, axes, cert) is cert
    for path in ("loop", "deviation"):
        cfg = load_stack_config(
            None, ["control.eject_boost=grid_margins", f"control.eject_boost_path={path}"]
        )
        out = with_boost_certificate(cfg, MODEL, fb, traj, axes, cert)
        figs = out["eject_boost"]["certificate"]
        assert out["eject_boost"]["ratio"] > 1.0
        from softarm.tasks.eject_boost import boost_window

        qls = {a: axes[a].solver.learning_matrices() for a in AXES}  # type: ignore[attr-defined]
        direct = boost_certificate(
            MODEL, fb, boost_window(cfg, MODEL, traj), n, qls, cfg.learning, path
        )
        assert figs["converges"] == all(c.converges for c in direct.values())
        assert out["converges"] == figs["converges"]
        assert (
            with_boost_certificate(cfg, MODEL, fb, traj, axes, {**cert, "converges": False})[
                "converges"
            ]
            is False
        )


def test_boost_with_the_planned_mass_schedule_is_a_config_error() -> None:
    from softarm.config import ConfigError, load_stack_config

    with pytest.raises((ConfigError, ValueError), match="mass_schedule"):
        load_stack_config(
            None, ["control.eject_boost=grid_margins", "pick_and_place.mass_schedule=planned"]
        )


def test_ramp_longer_than_the_release_hold_is_a_config_error() -> None:
    """Caught by the CLI's guard as a bad setting (exit 2), not reported as a bug."""
    from softarm.config import ConfigError, load_stack_config
    from softarm.control.trajectories import Phase, Trajectory
    from softarm.tasks.eject_boost import boost_window

    n = 60
    phases = (Phase("carry", 1, 20), Phase("place_dwell", 20, 27), Phase("release", 30, 37))
    z = np.zeros(n)
    traj = Trajectory(0.02, z, z, np.full(n, P_NOM), z, phases)
    cfg = load_stack_config(
        None, ["control.eject_boost=grid_margins", "control.eject_boost_ramp_s=0.3"]
    )
    with pytest.raises(ConfigError, match="eject_boost_ramp_s"):
        boost_window(cfg, MODEL, traj)
