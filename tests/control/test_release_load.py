"""The measured load at the release: the static hold inverted, the learnt offset, and what the
measured deviation does to the release excursion of an independent RK4 plant."""

from __future__ import annotations

import math

import pytest
from _control_standin import AxisPlant, StandInModel

from softarm.backends.base import Measurement, Vacuum
from softarm.config import PickAndPlace
from softarm.control.feedback import FeedbackConfig
from softarm.control.release_bound import release_torque_nm
from softarm.control.release_ff import release_weights
from softarm.control.release_load import LoadReference, held_load_kg
from softarm.control.release_timing import ReleaseTiming
from softarm.tasks.cycle import build_cycle
from softarm.tasks.grip_policy import GripScheduledPolicy

MODEL = StandInModel()
DT = 0.02
PBAR = 1.1
BELIEVED = 0.2


def _hold_dp_beta(beta: float, mass: float) -> float:
    """Δp_β [bar] that holds β [rad] with ``mass`` on the upright stand-in, by hand:
    η Δp = k β + (M/2 + m) g R0 cos β."""
    p = MODEL.axis_params("beta", PBAR)
    g = (MODEL.link_mass_kg / 2 + mass) * MODEL.gravity_m_s2 * MODEL.radius_m * math.cos(beta)
    return (p.k * beta + g) / p.eta


@pytest.mark.parametrize(("beta", "mass"), [(0.0, 0.2), (0.1, 0.23), (-0.2, 0.05)])
def test_held_load_inverts_the_static_balance(beta: float, mass: float) -> None:
    u = _hold_dp_beta(beta, mass)
    samples = [(0.0, u, 0.5, beta)] * 4
    assert held_load_kg(MODEL, "beta", PBAR, samples) == pytest.approx(mass, abs=1e-9)
    # the mean of the samples: a symmetric ripple of ±0.01 bar leaves it unchanged
    ripple = [(0.0, u + s, 0.5, beta) for s in (0.01, -0.01, 0.02, -0.02)]
    assert held_load_kg(MODEL, "beta", PBAR, ripple) == pytest.approx(mass, abs=1e-9)
    assert math.isnan(held_load_kg(MODEL, "beta", PBAR, []))
    # no gravity on α at the upright arm: no load torque to attribute
    assert math.isnan(held_load_kg(MODEL, "alpha", PBAR, samples))


def test_reference_is_the_mean_of_the_last_offsets_and_the_correction_is_bounded() -> None:
    ref = LoadReference(window=3, max_fraction=0.25)
    assert ref.correction(0.3, BELIEVED) == 0.0  # no reference yet: the believed load
    for m in (0.15, 0.16, 0.17, 0.18):  # offsets −0.05 … −0.02
        ref.record(m, BELIEVED)
    assert ref.reference() == pytest.approx(-0.03)  # the last three
    assert ref.correction(0.18, BELIEVED) == pytest.approx(0.01)
    assert ref.correction(0.40, BELIEVED) == pytest.approx(0.05)  # 25 % of 0.2 kg
    assert ref.correction(math.nan, BELIEVED) == 0.0
    ref.record(math.nan, BELIEVED)
    assert len(ref.offsets_kg) == 4
    frozen = LoadReference(frozen=True, reference_kg=-0.04)
    frozen.record(0.1, BELIEVED)
    assert frozen.offsets_kg == [] and frozen.reference() == -0.04


@pytest.mark.parametrize(("kw", "match"), [({"window": 0}, "window"), ({"max_fraction": 0}, "max")])
def test_bad_reference_settings_name_the_field(kw: dict[str, float], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        LoadReference(**kw)  # type: ignore[arg-type]


def _excursion(true_mass: float, removed_mass: float, delay_s: float = 0.003) -> float:
    """Peak |β| [°] over 5 periods after the release on the stand-in β axis (RK4, no feedback)
    held at β = 0 with ``true_mass`` (the command holds it exactly, as a settled loop does); at
    the release the designed weights remove ``removed_mass``'s share of the command."""
    p = MODEL.axis_params("beta", PBAR)
    per_kg = MODEL.gravity_m_s2 * MODEL.radius_m / p.eta  # [bar/kg] at β = 0
    g_link = MODEL.link_mass_kg / 2 * MODEL.gravity_m_s2 * MODEL.radius_m
    g_load = g_link + true_mass * MODEL.gravity_m_s2 * MODEL.radius_m
    plant = AxisPlant(p, MODEL.inertia(true_mass), gravity_nm=g_load, dt=DT, substeps=400)
    plant.x[2] = g_load
    tau = release_torque_nm(MODEL, 0.5, 0.0, PBAR, BELIEVED)["beta"]
    design = release_weights(MODEL, "beta", PBAR, BELIEVED, DT, delay_s, tau)
    peak = 0.0
    for n in range(-1, 5):
        u = g_load / p.eta - design.weight(n) * removed_mass * per_kg
        if n == 0:  # the release inside the period
            plant.dt, plant.substeps = delay_s, 60
            plant.step(u)
            plant.G, plant.J = g_link, MODEL.inertia(0.0)
            plant.dt, plant.substeps = DT - delay_s, 340
        plant.step(u)
        plant.dt, plant.substeps = DT, 400
        peak = max(peak, abs(math.degrees(plant.theta)))
    return peak


@pytest.mark.parametrize("true_mass", [0.23, 0.17])
def test_measured_deviation_cuts_the_excursion_of_an_off_nominal_object(true_mass: float) -> None:
    # the object is 15 % off the belief; the command before the release holds it. The load
    # measured from that command (offset learnt as 0 on a nominal object) removes its own share
    hold = [(0.0, _hold_dp_beta(0.0, true_mass), 0.5, 0.0)] * 5
    ref = LoadReference()
    ref.record(
        held_load_kg(MODEL, "beta", PBAR, [(0.0, _hold_dp_beta(0.0, BELIEVED), 0.5, 0.0)]), BELIEVED
    )
    dm = ref.correction(held_load_kg(MODEL, "beta", PBAR, hold), BELIEVED)
    assert dm == pytest.approx(true_mass - BELIEVED, abs=1e-9)
    believed = _excursion(true_mass, BELIEVED)
    measured = _excursion(true_mass, BELIEVED + dm)
    nominal = _excursion(BELIEVED, BELIEVED)
    assert believed > 2.0 * nominal  # the mismatch dominates the designed residual
    assert measured < 0.5 * believed


def _policy(timing: ReleaseTiming) -> tuple[GripScheduledPolicy, int]:
    cycle = build_cycle(PickAndPlace(), BELIEVED, MODEL.pbar_range_bar, dt_s=DT)
    t = cycle.trajectory
    pol = GripScheduledPolicy(
        MODEL, FeedbackConfig(), t, None, cycle.vacuum, 3.0,
        load_kg=BELIEVED, release_start=t.phase("E").start, grip_on_bar=-0.2,
        grip_off_bar=-0.1, ramp_steps=5, release=timing,
    )  # fmt: skip
    return pol, cycle.vacuum.index(Vacuum.EJECT)


def test_policy_removes_the_measured_deviation_and_records_its_offset() -> None:
    ref = LoadReference(window=1)
    ref.record(BELIEVED - 0.03, BELIEVED)  # an offset learnt before: measured 30 g low
    timing = ReleaseTiming(0.003, load=ref)
    pol, k_e = _policy(timing)
    t = pol.traj
    infos = {}
    for k in range(k_e + 3):
        a, b = float(t.alpha_rad[k]), float(t.beta_rad[k])
        pv = -0.6 if 20 <= k <= k_e else 0.3 if k > k_e else 0.0
        m = Measurement(k * 20, k * 0.02, k, k * 0.02 - 0.005, a, b, True, vacuum_bar=pv)
        _, infos[k] = pol.command(k, k * 0.02, m)
    rel = pol.release
    assert rel is not None and rel.design is not None
    # the hold measured from the policy's own commands over the 5 samples before the window
    hold = [
        (
            infos[k]["dp_alpha_bar"],
            infos[k]["dp_beta_bar"],
            float(t.alpha_rad[k]),
            float(t.beta_rad[k]),
        )
        for k in range(k_e - 6, k_e - 1)
    ]
    measured = held_load_kg(MODEL, "beta", float(t.pbar_bar[k_e]), hold)
    dm = min(max(measured - BELIEVED + 0.03, -0.05), 0.05)
    assert rel.measured_kg == pytest.approx(measured, rel=1e-12)
    assert infos[k_e + 2]["release_load_dev_kg"] == pytest.approx(dm)
    for n in (-1, 0, 1, 2):
        w = rel.design.weight(n)
        assert infos[k_e + n]["ff_mass_kg"] == pytest.approx(BELIEVED * (1 - w) - dm * w)
    # the cycle's offset joins the reference at k_E + 1
    assert ref.offsets_kg[-1] == pytest.approx(measured - BELIEVED)
