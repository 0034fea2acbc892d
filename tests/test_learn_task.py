"""Learning task: monotone decrease with an exact model (every step), certificate set, floor."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from softarm.backends.fake import FakeBackend
from softarm.control import trajectories as tr
from softarm.ilc import AxisProblem, DriverConfig, LearningDriver, TrialOutcome, lifted_matrix
from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial
from softarm.model.params import AxisParams
from softarm.simconfig import load_config
from softarm.tasks import learning as lt
from softarm.tasks import track_experiment as te

DT = 0.02  # the default outer period (timing.outer_rate_hz = 50)

PARAMS = AxisParams(eta=8.5, T=0.01, d=0.1, k=1.0)


def _model(cov: float | None = None) -> LPVModel:
    """Constant-in-p̄ model equal to the fake arm's parameters (an exact model), no gravity."""

    def poly(v: float) -> ParamPolynomial:
        return ParamPolynomial((v,), None if cov is None else (((cov * v) ** 2,),))

    ax = AxisModel(eta=poly(PARAMS.eta), T=poly(PARAMS.T), d=poly(PARAMS.d), k=poly(PARAMS.k))
    return LPVModel(0.2, 0.3479, (1.0, 1.2), ax, ax, gravity_m_s2=0.0)


def _cfg(*extra: str):  # type: ignore[no-untyped-def]
    return load_config(overrides=["learning.w_udot=0", "learning.preroll_s=0.4", *extra])


def test_pure_lifted_plant_error_decreases_at_every_iteration(tmp_path: Path) -> None:
    # e^{j+1} = w (P Pᵀ + w I)⁻¹ e^j for W_e = I, W_Δu = w I, W_u̇ = 0: a symmetric contraction,
    # so the error norm must fall strictly at every step (and the test fails if it ever rises).
    cfg, model = _cfg(), _model()
    fb = te.feedback_config(cfg, model)
    traj, _ = lt.task_trajectory("return", model, cfg)
    n = traj.n_samples
    nom = lt.nominal_systems(model, fb)
    P = {a: lifted_matrix(nom[a], n) for a in ("alpha", "beta")}
    refs = {a: lt.lifted_reference(traj, a) for a in P}
    axes = {
        a: AxisProblem(
            refs[a][0], lt.make_solver(nom[a], lt.make_weights(n, fb.dt_s, cfg.learning))
        )
        for a in P
    }

    def trial(u: dict[str, np.ndarray], index: int) -> TrialOutcome:
        d = {a: refs[a][1][0] + P[a] @ (refs[a][1] - refs[a][1][0]) for a in P}
        return TrialOutcome({a: P[a] @ u[a] + d[a] for a in P})

    drv = LearningDriver(
        axes,
        trial,
        tmp_path / "l",
        DriverConfig(12, correction_bound=10.0),
        None,
        override_certificate=True,
    )
    norms = [drv.step()["error_norm"] for _ in range(12)]
    for j in range(1, len(norms)):
        assert norms[j] < norms[j - 1], (j, norms)
    assert norms[-1] < 0.05 * norms[0]


def test_exact_model_on_fake_arm_decreases_at_every_iteration(tmp_path: Path) -> None:
    # The fake arm is the identified model exactly (linear, no delay, no noise, no gravity), so
    # the closed loop is the nominal P up to the p̄ level (constant parameters: none) and the same
    # contraction argument applies to the whole tracking stack. W_u̇ > 0 here: with W_u̇ = 0 the
    # near-zero first Markov parameter leaves a mode with ρ = 1 − O(σ²/W_Δu) = 1 to rounding,
    # which the certificate (rightly) does not accept.
    cfg, model = _cfg("learning.w_udot=3e-5"), _model()
    fb = te.feedback_config(cfg, model)
    # a 10° carry: far from the Δp limit and from the 0-bar clip, so the loop stays linear
    move = tr.carry(
        alpha_start_deg=-5,
        alpha_end_deg=5,
        lift_deg=2,
        load_kg=0.0,
        hold_after_s=1,
        pbar_bar=1.0,
        dt_s=DT,
    )
    traj = tr.concatenate([tr.hold(0.4, -5, 0, 1.0, name="preroll", dt_s=DT), move])
    n = traj.n_samples
    nom = lt.nominal_systems(model, fb)
    axes, certs = {}, {}
    for a in ("alpha", "beta"):
        sol = lt.make_solver(nom[a], lt.make_weights(n, fb.dt_s, cfg.learning))
        ref = lt.lifted_reference(traj, a)
        certs[a] = lt.certify_axis(sol, {"nominal": nom[a]}, ref)  # type: ignore[arg-type]
        axes[a] = AxisProblem(ref[0], sol)
    backend = FakeBackend(PARAMS, PARAMS)
    trial = lt.TrackingTrial(backend, model, fb, traj, settle_s=0.0, p_max_bar=3.0)
    frac = lt.preroll_samples(traj) / n + 0.2
    drv = LearningDriver(
        axes,
        trial,
        tmp_path / "l",
        DriverConfig(8, correction_bound=math.radians(60), max_masked_fraction=frac),
        certs,
    )
    recs = [drv.step() for _ in range(8)]
    rms = [r["axes"]["alpha"]["rms_deg"] for r in recs]
    # Strict decrease at every iteration until the error sits at its converged value: once an
    # iteration is within 0.1 % of the smallest error seen (the fixed point the certificate
    # predicts, ~0.3 % of iteration 0 here), changes are at the 1e-4 rounding level of the
    # 50 Hz simulation and carry no information about convergence.
    floor = min(rms)
    for j in range(1, len(rms)):
        if rms[j - 1] > 1.001 * floor:
            assert rms[j] < rms[j - 1], (j, rms)
    assert rms[-1] < 0.01 * rms[0]


def test_certificate_set_covers_grid_and_uncertainty() -> None:
    cfg, model = _cfg(), _model(cov=0.05)
    fb = te.feedback_config(cfg, model)
    plants = lt.certificate_plants(model, fb, "alpha", cfg.learning)
    grid = [k for k in plants if k.startswith("grid")]
    unc = [k for k in plants if k.startswith("uncertainty")]
    assert len(grid) == 5 * 4 * 3  # p̄ points × masses × latencies (0, τ_m, 2 τ_m: fractional)
    assert len(unc) == 3 * 2 * 16  # p̄ ∈ {lo, 1.10, hi} × m ∈ {0, m_max} × 2⁴ corners
    # without covariance there is no uncertainty set
    assert not [k for k in lt.certificate_plants(_model(), fb, "alpha", cfg.learning) if "unc" in k]


def test_certificate_fails_for_a_wildly_uncertain_model() -> None:
    # η ± 2σ with σ = 2 η: a loop gain ×5 destabilises the closed loop, so ρ(Q − L P_t) > 1.
    cfg, model = _cfg(), _model(cov=2.0)
    fb = te.feedback_config(cfg, model)
    traj, _ = lt.task_trajectory("return", model, cfg)
    nom = lt.nominal_systems(model, fb)
    sol = lt.make_solver(nom["alpha"], lt.make_weights(traj.n_samples, fb.dt_s, cfg.learning))
    plants = {"nominal": nom["alpha"], **lt.certificate_plants(model, fb, "alpha", cfg.learning)}
    cert = lt.certify_axis(sol, plants, lt.lifted_reference(traj, "alpha"))  # type: ignore[arg-type]
    assert not cert.converges and cert.rho_max > 1.0


def test_unknown_task_is_refused() -> None:
    with pytest.raises(ValueError, match="task"):
        lt.task_trajectory("juggle", _model(), _cfg())
