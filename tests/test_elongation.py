"""Elongation feedback: the twin reports R; the pick's PI loop on R (docs/elongation.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from softarm.backends.base import Command
from softarm.control.elongation import ElongationGains, ElongationLoop
from softarm.control.trajectories import min_jerk
from softarm.sim.backend import SimBackend
from softarm.simconfig import SimConfig, load_config
from softarm.tasks.pick_elongation import elongation_gains, elongation_loop

# --- the twin's motion capture --------------------------------------------------------------


def _radii(cfg: SimConfig, pbar: float, n: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    b = SimBackend(cfg, seed=seed)
    b.reset(np.full(3, pbar), settle_s=1.0)
    meas, truth, valid = [], [], []
    for _ in range(n):
        m = b.step(Command(np.full(3, pbar)))
        meas.append(m.radius_m)
        truth.append(b.truth.radius_m)
        valid.append(m.valid)
    v = np.asarray(valid)
    r = np.asarray(meas)
    assert np.array_equal(np.isnan(r), ~v)  # R is NaN exactly on the invalid frames
    return r[v], np.asarray(truth)[v]


@pytest.mark.parametrize("pbar", [1.0, 1.2])
def test_capture_reports_the_radius_with_the_marker_noise(cfg: SimConfig, pbar: float) -> None:
    r, t = _radii(cfg, pbar, 400)
    sigma = 1e-3 * cfg.twin.mocap.marker_noise_mm
    # the radial component of an isotropic 3-D marker noise has the per-coordinate σ; the
    # sample σ of 400 draws lies within ±4·σ/√(2·400) = ±14 % of it
    assert abs(np.std(r - t) / sigma - 1.0) < 4 / math.sqrt(800)
    assert abs(np.mean(r - t)) < 4 * sigma / math.sqrt(r.size)
    # the paper's R(p̄) (Fig. 9): 347.9 mm at 1.0 bar, 353.9 mm at 1.2 bar
    assert abs(np.mean(r) - (0.3479 + 0.030 * (pbar - 1.0))) < 2e-4


def test_dropped_frames_have_no_radius() -> None:
    b = SimBackend(load_config(overrides=["twin.mocap.dropout_probability=0.2"]), seed=2)
    b.reset(np.full(3, 1.1), settle_s=0.2)
    ms = [b.step(Command(np.full(3, 1.1))) for _ in range(200)]
    invalid = [m for m in ms if not m.valid]
    assert len(invalid) > 10
    assert all(math.isnan(m.radius_m) for m in invalid)
    assert all(math.isfinite(m.radius_m) for m in ms if m.valid)


# --- the loop on a plant of its own ---------------------------------------------------------
N_HOLD, N_RAMP, N_DWELL = 5, 20, 6
LO, HI = 1.0, 1.2


def _plan() -> tuple[np.ndarray, tuple[int, int], tuple[int, int]]:
    s = min_jerk(N_RAMP)[1:]
    up, down = LO + (HI - LO) * s, HI - (HI - LO) * s
    p = np.concatenate([np.full(N_HOLD, LO), up, np.full(N_DWELL, HI), down, np.full(10, LO)])
    a0 = N_HOLD
    r0 = N_HOLD + N_RAMP + N_DWELL
    return p, (a0, r0), (r0, r0 + N_RAMP)


def _gains(**kw: float) -> ElongationGains:
    base = dict(r0_m=0.3479, slope_m_per_bar=0.030, pbar0_bar=1.0, ki=0.2, kp=0.2,
                pbar_min_bar=LO, pbar_max_bar=HI + 0.2)  # fmt: skip
    return ElongationGains(**{**base, **kw})  # type: ignore[arg-type]


def _run(
    loop: ElongationLoop | None,
    slope_true: float,
    wall_m: float = math.inf,
    nan_at: frozenset[int] = frozenset(),
    seal_at: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A plant R_n = R0 + g_true (p̄_{n−1} − p0), capped at a wall; returns p̄, R, δp̄."""
    plan, _, _ = _plan()
    p_prev, rs, ps, ds = LO, [], [], []
    for n in range(plan.size):
        r = min(0.3479 + slope_true * (p_prev - 1.0), wall_m)
        meas = math.nan if n in nan_at else r
        sealed = seal_at is not None and n >= seal_at
        d = 0.0 if loop is None else loop.update(n, meas, sealed)
        p_prev = plan[n] + d
        rs.append(r)
        ps.append(p_prev)
        ds.append(d)
    return np.asarray(ps), np.asarray(rs), np.asarray(ds)


def test_feedback_restores_the_reach_of_a_weaker_arm() -> None:
    plan, active, retract = _plan()
    g = _gains()
    ref_top = g.reference_m(HI)
    _, r_ff, _ = _run(None, 0.7 * 0.030)
    _, r_fb, d = _run(ElongationLoop(g, plan, active, retract), 0.7 * 0.030)
    end = active[1] - 1
    assert ref_top - r_ff[end] == pytest.approx(0.3 * 0.030 * (HI - LO), rel=1e-9)  # 1.8 mm short
    # the weaker plant lowers the per-step loop gain to 0.7 (ki + kp): 1.8 mm → < 0.36 mm
    assert abs(ref_top - r_fb[end]) < 0.2 * (ref_top - r_ff[end])
    assert 0.8 * (HI - LO) * (1 / 0.7 - 1) < d[end] <= (HI - LO) * (1 / 0.7 - 1)  # of 0.086 bar
    assert d[retract[1] - 1] == pytest.approx(0.0, abs=1e-12)  # faded out over the retract
    assert np.all(d[: active[0]] == 0.0) and np.all(d[retract[1] :] == 0.0)


def test_without_any_radius_the_pick_is_the_feedforward_ramp() -> None:
    plan, active, retract = _plan()
    p, _, d = _run(ElongationLoop(_gains(), plan, active, retract), 0.021,
                   nan_at=frozenset(range(plan.size)))  # fmt: skip
    assert np.all(d == 0.0)
    np.testing.assert_array_equal(p, plan)


def test_a_wall_holds_p_at_its_limit_without_windup() -> None:
    plan, active, retract = _plan()
    g = _gains()
    loop = ElongationLoop(g, plan, active, retract)
    p, _, _ = _run(loop, 0.030, wall_m=0.3479 + 0.030 * 0.05)  # the face 1.5 mm out
    assert np.max(p) <= g.pbar_max_bar + 1e-12
    assert p[active[1] - 1] == pytest.approx(g.pbar_max_bar)  # pressed to the limit
    # anti-windup: the integrator stops at the limit instead of growing with the error
    assert loop.integ <= g.pbar_max_bar - LO + 1e-9


def test_the_seal_holds_the_correction() -> None:
    plan, active, retract = _plan()
    seal = active[0] + 12
    _, _, d = _run(ElongationLoop(_gains(), plan, active, retract), 0.021, seal_at=seal)
    assert d[seal] == d[seal - 1] and np.all(d[seal : retract[0]] == d[seal - 1])
    assert d[seal - 1] > 0.0


def test_gains_come_from_the_arm_description() -> None:
    cfg = load_config(
        overrides=[
            "arm.radius_m=0.40",
            "arm.elongation_m_per_bar=0.05",
            "arm.pbar_range_bar=[0.8,1.3]",
        ]
    )
    g = elongation_gains(cfg)
    assert (g.r0_m, g.slope_m_per_bar, g.pbar0_bar) == (0.40, 0.05, 0.8)
    assert g.pbar_max_bar == pytest.approx(1.3 + cfg.pick_and_place.elongation.max_raise_bar)
    assert g.reference_m(1.3) == pytest.approx(0.425)


def test_feedforward_mode_opens_the_loop() -> None:
    from softarm.tasks.cycle import build_cycle

    cfg = load_config()
    t = build_cycle(cfg.pick_and_place, 0.2, cfg.arm.pbar_range_bar, dt_s=0.02).trajectory
    open_loop = elongation_loop(cfg, t)
    assert not open_loop.closed
    n = t.phase("approach").start + 5
    assert open_loop.update(n, 0.30, False) == 0.0  # 48 mm short, yet the ramp alone
    assert open_loop.error_m == pytest.approx(open_loop.ref_m - 0.30)
    fb = cfg.model_copy(
        update={"pick_and_place": cfg.pick_and_place.model_copy(
            update={"elongation": cfg.pick_and_place.elongation.model_copy(
                update={"mode": "feedback"})})}
    )  # fmt: skip
    loop = elongation_loop(fb, t)
    assert loop.closed and loop.update(n, 0.30, False) > 0.0
    assert loop.active == (t.phase("approach").start, t.phase("adhere").stop)


@pytest.mark.parametrize(
    ("field", "value"), [("slope_m_per_bar", 0.0), ("ki", 1.0), ("pbar_max_bar", 0.9)]
)
def test_bad_gains_are_refused(field: str, value: float) -> None:
    with pytest.raises(ValueError, match="elongation"):
        _gains(**{field: value})


def test_the_map_is_identified_from_a_ramp() -> None:
    from softarm.tasks.elongation_record import fit_elongation

    rng = np.random.default_rng(0)
    p = 1.0 + 0.063 * min_jerk(8)
    r = 0.3479 + 0.021 * (p - 1.0) + 1e-4 * rng.standard_normal(p.size)
    fit = fit_elongation(p, r, 1.0)
    assert fit is not None
    # σ of the slope: 0.1 mm / (√Σ(p − p̄)²) ≈ 2.4 mm/bar here; 4σ
    sxx = float(np.sum((p - p.mean()) ** 2))
    assert abs(fit[1] - 0.021) < 4 * 1e-4 / math.sqrt(sxx)
    assert fit_elongation(np.full(9, 1.0), r, 1.0) is None  # no p̄ spread: no slope
    r[:6] = np.nan
    assert fit_elongation(p, r, 1.0) is None  # fewer than 4 finite samples


# --- on the twin: an arm 3 mm shorter than its description ---------------------------------
def _sheet_model() -> object:
    """A plausible identified model (a parameter sheet, not the twin's internals)."""
    from softarm.model.lpv import AxisModel, LPVModel, ParamPolynomial

    ax = AxisModel(
        eta=ParamPolynomial((8.5,)),
        T=ParamPolynomial((0.01,)),
        d=ParamPolynomial((0.1,)),
        k=ParamPolynomial((-1.0, 10.0)),
    )
    return LPVModel(0.2, 0.3479, (1.0, 1.2), ax, ax)


def _one_pick(mode: str) -> dict[str, object]:
    from softarm.backends.registry import make_cell
    from softarm.pipeline.cycle_trial import cycle_trial
    from softarm.pipeline.pick_and_place import build_cycle

    cfg = load_config(
        overrides=["twin.mechanics.radius_m=0.3449", f"pick_and_place.elongation.mode={mode}"]
    )
    model = _sheet_model()
    cyc = build_cycle(cfg, model)
    trial = cycle_trial(cfg, make_cell("sim", cfg, seed=0), model, cyc)
    zero = {a: np.zeros(cyc.trajectory.n_samples) for a in ("alpha", "beta")}
    return trial.run(zero, 0)[1]


@pytest.mark.slow
def test_feedback_seals_where_the_ramp_falls_short() -> None:
    """At p̄_hi the short arm's rest length (350.9 mm) stays short of the face (351 mm): the
    ramp never touches it; the loop raises p̄ until the cup presses and the seal is measured."""
    ff, fb = _one_pick("feedforward"), _one_pick("feedback")
    assert not ff["measured"]["sealed"] and ff["elongation"]["dpbar_max_bar"] == 0.0
    # touching at most: a 1 N press is 0.2 mm into the 5000 N/m contact, and the largest of
    # ~25 measured frames adds up to 3σ = 0.3 mm of marker noise
    assert ff["elongation"]["reach_max_mm"] < 351.0 + 0.2 + 0.3
    assert fb["measured"]["sealed"]
    assert 0.05 < fb["elongation"]["dpbar_max_bar"] <= 0.2 + 1e-9  # within max_raise_bar
