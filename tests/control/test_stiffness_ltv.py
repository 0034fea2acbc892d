"""Planned p̄(t) and the LTV lifted closed loop: the lifted map against the stepped loop."""

from __future__ import annotations

import numpy as np
import pytest
from _control_standin import StandInModel

from softarm.control import stiffness_path as sp
from softarm.control import trajectories as tr
from softarm.control.closed_loop import plant_matrices, realised_closed_loop, zoh
from softarm.control.feedback import FeedbackConfig, FeedbackController
from softarm.ilc import ltv
from softarm.ilc.lifted import lifted_matrix
from softarm.ilc.norm_optimal import NormOptimalILC
from softarm.ilc.weights import ILCWeights
from softarm.tasks.learning import to_siso

MODEL = StandInModel()
CFG = FeedbackConfig(dp_limit_bar=10.0)  # no saturation: the linear loop is exact
DT = CFG.dt_s
N = 120


def _pbar_path() -> np.ndarray:
    k = np.arange(N)
    return 1.0 + 0.2 * np.clip((k - 20) / 50.0, 0.0, 1.0) ** 2 * (k < 95)  # ramps, a step down


def _stepped(axis: str, pbar: np.ndarray, mass: np.ndarray, r: np.ndarray, delay: int):
    """The runner's controller step by step on the exactly sampled plant at each (p̄_k, m_k)."""
    ctrl = FeedbackController(MODEL, CFG)
    state, x, line, ys = ctrl.initial_state(), np.zeros(3), [0.0] * delay, []
    n = 0 if axis == "alpha" else 1
    for k, rk in enumerate(r):
        y = line[0] if delay else float(x[0])
        ys.append(y)
        ref, meas = [0.0, 0.0], [0.0, 0.0]
        ref[n], meas[n] = float(rk), y
        state, dp, _ = ctrl.step(state, tuple(ref), tuple(meas), float(pbar[k]), float(mass[k]))
        A, B, _ = plant_matrices(MODEL, axis, float(pbar[k]), float(mass[k]))
        Phi, Gam = zoh(A, B, DT)
        if delay:
            line = [*line[1:], float(x[0])]
        x = Phi @ x + Gam[:, 0] * dp[n]
    ys.append(line[0] if delay else float(x[0]))
    return np.array(ys)


@pytest.mark.parametrize(("axis", "delay"), [("alpha", 0), ("beta", 2)])
def test_ltv_lifted_matches_the_stepped_loop(axis: str, delay: int) -> None:
    # P r must reproduce y_1..y_N of the controller stepping through the time-varying plant,
    # to rounding (the only difference is the order of floating-point operations).
    pbar = _pbar_path()
    mass = np.where(np.arange(N) < 60, 0.2, 0.0)
    rng = np.random.default_rng(3)
    r = np.cumsum(rng.normal(0.0, 0.01, N))
    loops = ltv.ltv_loops(MODEL, CFG, axis, pbar, mass, delay)
    P = ltv.ltv_lifted(loops)
    y = _stepped(axis, pbar, mass, r, delay)
    np.testing.assert_allclose(P @ r, y[1:], rtol=0, atol=1e-10 * np.max(np.abs(y)))
    np.testing.assert_allclose(ltv.ltv_response(loops, r), y[1:], rtol=0, atol=1e-12)
    # and it is really time varying: the LTI lifting at the first p̄ misses it
    P0 = lifted_matrix(to_siso(realised_closed_loop(MODEL, CFG, axis, 1.0, 0.2, delay)), N)
    assert np.max(np.abs(P0 @ r - y[1:])) > 1e-4


def test_ltv_equals_lti_for_a_constant_path() -> None:
    loops = ltv.ltv_loops(MODEL, CFG, "alpha", np.full(N, 1.1), 0.1, 1)
    P0 = lifted_matrix(to_siso(realised_closed_loop(MODEL, CFG, "alpha", 1.1, 0.1, 1)), N)
    np.testing.assert_allclose(ltv.ltv_lifted(loops), P0, rtol=0, atol=1e-13)


def test_ltv_certificate_of_the_norm_optimal_law() -> None:
    # The law designed on the LTV model with the config's default weights (W_e 1, W_Δu 0.05,
    # W_u̇ 3e-5), certified on itself: the rate weight makes Q < I, so ρ < 1 and σ_max < 1.
    pbar, mass = _pbar_path(), np.full(N, 0.2)
    P = ltv.ltv_lifted(ltv.ltv_loops(MODEL, CFG, "beta", pbar, mass))
    w = ILCWeights.create(N, DT, 1.0, 0.05, 3e-5)
    Q, L = NormOptimalILC(P, w).learning_matrices()
    cert = ltv.ltv_certificate(Q, L, {"own": P})
    assert cert.rho_max < 1.0 and cert.sigma_max < 1.0
    # the same path with 3 samples of loop delay: the certificate must see the change
    P2 = ltv.ltv_lifted(ltv.ltv_loops(MODEL, CFG, "beta", pbar, mass, 3))
    worse = ltv.ltv_certificate(Q, L, {"own": P, "delayed": P2})
    assert worse.sigma_max > cert.sigma_max


def test_torque_disturbance_response_shrinks_when_stiffer() -> None:
    # The stand-in's k rises 20 % over the range; the controller cancels k, but the torque
    # disturbance meets the plant before the controller acts: a stiffer joint deflects less.
    w = np.zeros(N)
    w[30] = 0.05 / DT  # 0.05 N·m·s of angular impulse over one sample
    peaks = []
    for p in (1.0, 1.2):
        loops = ltv.ltv_loops(MODEL, CFG, "alpha", np.full(N, p), 0.1)
        g = ltv.torque_columns(MODEL, loops)
        peaks.append(np.max(np.abs(ltv.ltv_response(loops, np.zeros(N), None, w, g))))
    assert peaks[1] < 0.97 * peaks[0]


def _cycle_like(return_hold: int = 0) -> tr.Trajectory:
    n_phase = {"pick": 20, "carry": 30, "place_dwell": 7, "eject": 3, "release": 7, "return": 15}
    if return_hold:
        n_phase["return_hold"] = return_hold
    k, phases = 1, []
    for name, m in n_phase.items():
        phases.append(tr.Phase(name, k, k + m))
        k += m
    n = k + 10
    z = np.zeros(n)
    return tr.Trajectory(DT, z, z, np.full(n, 1.0), z, tuple(phases))


def test_basis_is_a_bounded_smooth_partition() -> None:
    t = _cycle_like()
    phi = sp.basis(t)
    assert phi.shape == (3, t.n_samples)
    assert np.all(phi >= -1e-15) and np.all(phi.sum(axis=0) <= 1.0 + 1e-12)
    # 0 before the carry and after the return: the cycle closes
    assert np.all(phi[:, : t.phase("carry").start] == 0.0)
    assert np.all(phi[:, t.phase("return").stop - 1 :] == 0.0)
    # the eject function holds 1 through the ejection
    assert np.all(phi[1, t.phase("eject")] == 1.0)
    # min-jerk edges: no jump larger than the steepest min-jerk step of the shortest segment
    assert np.max(np.abs(np.diff(phi, axis=1))) < 0.5


def test_rise_hold_basis_holds_the_return_and_closes_over_the_return_hold() -> None:
    t = _cycle_like(return_hold=12)
    hat, rh = sp.basis(t), sp.basis(t, "rise_hold")
    ret, hold = t.phase("return"), t.phase("return_hold")
    mid = (ret.start - 1 + ret.stop - 1) // 2
    assert np.array_equal(hat[:, : mid + 1], rh[:, : mid + 1])  # the same up to the return's middle
    assert np.all(rh[2, mid : ret.stop] == 1.0) and hat[2, ret.stop - 1] == 0.0
    assert np.all(rh[:, hold.stop - 1 :] == 0.0)  # the cycle still closes
    assert np.all(np.diff(rh[2, ret.stop - 1 : hold.stop]) <= 1e-15)
    assert np.all(rh.sum(axis=0) <= 1.0 + 1e-12) and np.all(rh >= -1e-15)
    # without a return hold there is nothing to fall over: the hat
    assert np.array_equal(sp.basis(_cycle_like(), "rise_hold"), sp.basis(_cycle_like()))
    with pytest.raises(ValueError, match="return_shape"):
        sp.basis(t, "bump")


def test_apply_path_bounds_and_names_the_coefficient() -> None:
    t = _cycle_like()
    path = sp.StiffnessPath(carry_bar=0.1, eject_bar=0.2)
    out = sp.apply_path(t, path, (1.0, 1.2))
    assert np.max(out.pbar_bar) == pytest.approx(1.2)
    assert out.pbar_bar[t.phase("eject")].min() == pytest.approx(1.2)
    np.testing.assert_allclose(sp.max_coefficients(t, (1.0, 1.2)), 0.2, atol=1e-12)
    with pytest.raises(tr.TrajectoryError, match=r"stiffness_path.eject_bar.*allowed \[0, 0.200\]"):
        sp.apply_path(t, sp.StiffnessPath(eject_bar=0.25), (1.0, 1.2))
    with pytest.raises(ValueError, match=r"stiffness_path.carry_bar must be in \[0, 5\]"):
        sp.StiffnessPath(carry_bar=-0.1)
    assert sp.apply_path(t, sp.StiffnessPath(), (1.0, 1.2)) is t


# --- the cycle: config hook, predictions and the outer optimisation -------------------------------
def _cycle_setup(path=(0.0, 0.0, 0.0)):
    from softarm import pipeline
    from softarm.config import load_stack_config
    from softarm.tasks import track_experiment as te

    over = [f"pick_and_place.stiffness_path_bar=[{path[0]}, {path[1]}, {path[2]}]"]
    cfg = load_stack_config(None, over)
    return cfg, pipeline.build_cycle(cfg, MODEL).trajectory, te.limits(cfg)


def test_config_applies_the_path_and_refuses_a_path_beyond_the_range() -> None:
    from softarm.config import ConfigError, load_stack_config
    from softarm.pipeline.errors import UserError

    _, base, _ = _cycle_setup()
    _, stiff, _ = _cycle_setup((0.2, 0.1, 0.0))
    sl = base.phase("eject")
    np.testing.assert_allclose(stiff.pbar_bar[sl], base.pbar_bar[sl] + 0.1, atol=1e-12)
    assert np.max(stiff.pbar_bar[base.phase("carry")]) == pytest.approx(1.2)
    np.testing.assert_array_equal(stiff.pbar_bar[: base.phase("carry").start],
                                  base.pbar_bar[: base.phase("carry").start])  # fmt: skip
    with pytest.raises(UserError, match=r"stiffness_path.carry_bar = 0.3 .*allowed \[0, 0.200\]"):
        _cycle_setup((0.3, 0.0, 0.0))
    with pytest.raises((ConfigError, ValueError), match="stiffness_path_bar"):
        load_stack_config(None, ["pick_and_place.stiffness_path_bar=[-0.1, 0, 0]"])


def test_predictions_and_optimisation_on_the_stand_in() -> None:
    from softarm.tasks import stiffness_opt as so

    _, base, lim = _cycle_setup()
    _, stiff, _ = _cycle_setup((0.0, 0.2, 0.0))
    ref = so.predict(MODEL, CFG, base, base, lim, 1)
    fig = so.predict(MODEL, CFG, stiff, base, lim, 1)
    for a in ("alpha", "beta"):
        # k rises 20 % over the range: the load-release step and the impulse deflect less
        assert fig["eject_step_peak_deg"][a] < 0.95 * ref["eject_step_peak_deg"][a]
        assert fig["eject_peak_deg"][a] < ref["eject_peak_deg"][a]
    assert fig["pressure_integral_bar2_s"] > 0.0 == ref["pressure_integral_bar2_s"]
    assert fig["headroom_min_bar"] < ref["headroom_min_bar"]  # the cost: less Δp before p_max
    # a heavy pressure weight keeps p̄ constant; without it the path goes to its bounds
    cheap = so.optimise(MODEL, CFG, base, lim, so.OptimisationSettings(lam=1e4), 1)
    free = so.optimise(MODEL, CFG, base, lim, so.OptimisationSettings(lam=0.0), 1)
    assert max(cheap["coefficients_bar"].values()) < 0.01
    assert free["coefficients_bar"]["eject_bar"] == pytest.approx(0.2, abs=1e-6)
    assert free["objective"] < free["objective_constant"] and free["converged"]
