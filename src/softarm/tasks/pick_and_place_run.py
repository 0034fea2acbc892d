r"""Stages of the pick-and-place pipeline after the phases are learnt: joint learning, trials,
metrics (the command ``softarm pick-and-place`` wires them to the twin).

Joint learning
--------------
The serial norm-optimal ILC of :mod:`softarm.tasks.learning` on the whole pre-rolled cycle
(horizon N = pre-roll + 140 samples by default), started from the warm start
:func:`softarm.tasks.cycle.warm_start`, with the same nominal closed loop, weights and
certificate set as the phases learnt alone. Iteration j runs the correction :math:`u^j` on the
backend with the object in place (trial index j); the driver skips the update of a trial the
stack measured as bad (:class:`softarm.tasks.pick_and_place.MeasuredGrip`). Learning stops after
the configured iterations or, with ``pick_and_place.converged_rel`` > 0, once converged.

The approach and adhere samples weigh ``pick_and_place.seal_weight`` times more
(:func:`joint_error_weight`); when the certificate of that law does not converge, the factor is
halved down to 1 until it does (:func:`_joint_problem`; ``certificate.json`` records it).

The correction used afterwards is the driver's best: the lowest error norm among the valid
trials that the stack did not measure as failed (a missed pick or a lost load:
:class:`~softarm.tasks.cycle_trial.CycleTrial`, which says why the error norm and not a phase
score judges). Measured on an arm with 30 % less actuation gain (η 7 instead of 10 N·m/bar,
re-identified, seed 1): a missed pick at iteration 31, whose norm covers phase I only, was
chosen as the best and gave 2 of 30 trials; excluding it, the norm chooses iteration 13
(28 of 30). ``pick_and_place.joint_best_growth_limit`` also reverts a drift away from the best.

The trials repeat where the kept correction lands the object, so with ``joint_keep``
'best_landing' (or 'auto' with full steps) the pipeline keeps the lowest norm among the judged
iterations whose *measured* landing (the planned landing + the landing residual the stack
measured at the release) is within ``pick_and_place.eject_landing_target_m``
(:mod:`softarm.tasks.keep_landing`, :func:`_landing_choice`; fallbacks there); 'best' keeps the
driver's best; 'last_landing' (and 'auto' with the decreasing step,
``pick_and_place.joint_step_decay_start``) the last judged iteration that lands.
``learnt_correction.json`` records the rule, the target and every iteration's
landing (keyed by driver trial = iteration + 1).

With an object of unknown mass (``pick_and_place.object_mass_prior_kg``) every iteration
carries its own object, so one trial judges the object as much as the correction: the
correction used is the mean of those the valid, not-failed trials of the last half ran
(:func:`mean_good_correction`, iterate averaging). Measured against the lowest norm and the last
iteration on two range runs (docs/mass_estimation.md): 128 of 130 trials against 123 and 127.

Files in ``RUN/joint/``: ``learning/`` (driver state), ``certificate.json``,
``warm_start_correction.json``, ``learnt_correction.json``, ``iterations.jsonl`` (one trial
record per iteration), ``warm_start_cycle.h5`` and ``final_cycle.h5`` (signals with the truth
channels, pre-roll cut so t = 0 is the start of the cycle), ``metrics.json``, ``figures/``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from softarm.ilc import DriverConfig, LearningAborted, LearningDriver
from softarm.ilc.storage import read_json
from softarm.model.params import AXES
from softarm.results import append_manifest, load_signals, read_manifest, save_signals, write_json
from softarm.tasks import cycle as cy
from softarm.tasks import keep_landing as kl
from softarm.tasks import learning as lt
from softarm.tasks import pick_and_place as pp
from softarm.tasks.eject_boost_cert import with_boost_certificate
from softarm.tasks.policy_factory import eject_model

Progress = Callable[[int, int], None]
JOINT_INDEX = 0
ITER0_INDEX = 1_000_000
TRIAL_INDEX = 2_000_000


class CertificateRefused(ValueError):
    """The joint learning law is not certified and no override was given."""


def _save_log(path: Path, trial: pp.CycleTrial, attrs: dict[str, Any]) -> None:
    log = trial.last_log
    assert log is not None
    cut = max(lt.preroll_samples(trial.cycle.trajectory) - 1, 0)
    save_signals(path, log.tail(cut), {**attrs, "preroll_samples_cut": cut})


def joint_error_weight(cycle: cy.Cycle, w_e: float, seal_factor: float) -> np.ndarray:
    r"""Diagonal :math:`W_e` [1/rad²] of the joint learning: ``w_e`` everywhere, ×
    ``seal_factor`` on the outputs of the phases ``approach`` and ``adhere``.

    The cup seals only if the angles are within about 1° of the object when it touches it
    (8 mm lateral at 351 mm): the learning must not trade accuracy there for less sag after the
    seal. :math:`W_{\Delta u}` is scaled by the same factor (``w_du · W_e / w_e``) so the
    local learning gain, and with it the certificate's robustness, stays that of the phases
    (factor 10: worst ρ 0.89 over the certified plants instead of 0.63; factor 10 on W_e alone:
    0.97). Output k of the lifted window is trajectory sample k + 1.
    """
    t = cycle.trajectory
    w = np.full(t.n_samples, float(w_e))
    lo, hi = t.phase("approach").start, t.phase("adhere").stop
    w[max(lo - 1, 0) : max(hi - 1, 0)] *= seal_factor
    return w


def _joint_problem(cfg: Any, model: Any, fb: Any, cycle: cy.Cycle, valve: Any = None) -> Any:
    """The joint ILC problem with the largest seal factor ``pick_and_place.seal_weight``,
    halved down to 1, whose certificate converges (the first, not converging, when none does).

    The seal weighting is a preference, the certificate the gate: on an arm with a 100 Hz,
    10 ms motion capture (identified τ 12 ms, the certified delays 0–3 samples) the factor 10
    gave ρ 1.15 at a delay of 3 samples, the factor 1 0.97 (``cert["seal_weight"]`` records
    the one used).
    """
    ls, factor, first = cfg.learning, float(cfg.pick_and_place.seal_weight), None
    while True:
        w_e = joint_error_weight(cycle, ls.w_e, factor)
        w_du = ls.w_du * w_e / ls.w_e if ls.w_e > 0 else None
        problem = lt.ilc_problem(
            model, fb, cycle.trajectory, ls, w_e=w_e, w_du=w_du,
            p_max_bar=cfg.safety.max_pressure_bar, valve=valve,
        )  # fmt: skip
        problem.summary["seal_weight"] = factor
        first = first or problem
        if problem.summary["converges"] or factor <= 1.0:
            return problem if problem.summary["converges"] else first
        factor = max(factor / 2.0, 1.0)


def joint_learning(
    run_dir: Path,
    cfg: Any,
    model: Any,
    trial: pp.CycleTrial,
    sources: Mapping[str, cy.PhaseSource] | None,
    n_iter: int,
    override_certificate: bool,
    progress: Progress | None = None,
    initial: Mapping[str, np.ndarray] | None = None,
    valve_rates: Any = None,
    after_step: Callable[[int], None] | None = None,
    on_start: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """Warm start + joint learning in ``run_dir`` (``RUN/joint``); returns its metrics.
    ``valve_rates``: the identified rate limits of the constrained update (else the stated);
    ``after_step(n)`` is called after every completed iteration, n the iterations completed
    (e.g. to save the trials' gain reference just after the driver's state, for a resume), and
    ``on_start(n)`` once before the first, n the iterations the driver resumed after.

    The learning starts from ``initial`` [rad per axis, on the pre-rolled cycle] when given
    (a correction learnt on another cycle, resampled), else from the warm start of ``sources``.
    """
    cycle, ppc = trial.cycle, cfg.pick_and_place
    traj = cycle.trajectory
    fb = trial.tracking.fb
    warm = _initial_correction(cycle, sources, initial, ppc.seam_blend_samples)
    write_json(run_dir / "warm_start_correction.json", {a: warm[a] for a in AXES})
    problem = _joint_problem(cfg, model, fb, cycle, valve_rates)
    axes, certs, cert = problem.axes, problem.certificates, problem.summary
    cert = with_boost_certificate(cfg, model, fb, traj, problem.axes, cert)
    write_json(run_dir / "certificate.json", cert)
    if not cert["converges"] and not override_certificate:
        raise CertificateRefused(
            f"joint learning refused: certificate failed (spectral radius "
            f"{cert['spectral_radius']}); pass --override-certificate"
        )
    dcfg = DriverConfig(
        n_trials=n_iter + 1,
        correction_bound=math.radians(ppc.correction_bound_deg),
        # a missed pick masks everything after phase I (it still teaches the pick)
        max_masked_fraction=0.95,
        best_growth_limit=ppc.joint_best_growth_limit,
        step_decay_start=ppc.joint_step_decay_start,
        step_decay_trials=ppc.joint_step_decay_trials,
    )
    driver = LearningDriver(
        axes,
        trial,
        run_dir / "learning",
        dcfg,
        certs,
        override_certificate=override_certificate,
        resume=True,
        initial_correction=warm,
        index_offset=JOINT_INDEX,
        constrained=problem.constrained,
        kick_model=lt.kick_model(model, fb, traj.n_samples),
    )
    it_file = run_dir / "iterations.jsonl"
    done_iters = {r["iteration"] for r in read_manifest(it_file)}
    ran = False
    if on_start is not None:
        on_start(driver.state.trial)
    while driver.state.trial < dcfg.n_trials:
        j = driver.state.trial
        try:
            driver.step()
        except LearningAborted as exc:
            raise RuntimeError(f"joint learning aborted: {exc}") from None
        ran = True
        if after_step is not None:
            after_step(driver.state.trial)
        assert trial.last is not None
        if j not in done_iters:
            append_manifest(it_file, {"iteration": j, **trial.last})
        if j == 0:
            _save_log(run_dir / "warm_start_cycle.h5", trial, {"iteration": 0, "kind": "warm"})
        if progress is not None:
            progress(j + 1, dcfg.n_trials)
        if pp.converged(driver.state.history, ppc.converged_rel):
            break
    if ran:
        last = driver.state.trial - 1
        _save_log(run_dir / "final_cycle.h5", trial, {"iteration": last, "kind": "final"})
    st = driver.state
    iterations = read_manifest(it_file)
    used, corr, rule = st.best_trial, driver.best_correction, "best"
    unknown = cy.mass_unknown(cfg)
    landings = kl.landing_table(eject_model(cfg, model), iterations, unknown)
    if keeps_mean(ppc.joint_keep, unknown):
        if good := mean_good_correction(run_dir / "learning", warm):
            (used, corr), rule = good, "mean of the last half"
    elif ppc.joint_keep != "best":
        used, corr, rule = _landing_choice(run_dir / "learning", st, driver, warm, landings, cfg)
    write_json(
        run_dir / "learnt_correction.json",
        {
            "trial": used,
            "rule": rule,
            "landing_target_m": ppc.eject_landing_target_m,
            "landings": _landing_json(landings),
            **{a: corr[a] for a in AXES},
        },
    )
    if cy.mass_unknown(cfg) and ppc.object_mass_prior_kg is not None:
        from softarm.tasks.eject_landing import write_landing_residual

        write_landing_residual(run_dir, iterations, tuple(ppc.object_mass_prior_kg))
    metrics = _joint_metrics(st, iterations, traj, initial is None, cert)
    metrics |= {"used_trial": used, "used_rule": rule, "landings": _landing_json(landings)}
    write_json(run_dir / "metrics.json", metrics)
    return metrics


def _trial_corrections(
    learn_dir: Path, warm: Mapping[str, np.ndarray]
) -> tuple[int, list[tuple[int, dict[str, np.ndarray]]]]:
    """(number of trials, [(trial number, correction [rad])]) of the driver's run in
    ``learn_dir``: the corrections of its valid trials not measured as failed, in order, for the
    axes of ``warm``. The correction a trial ran is the state saved after the trial before it
    (``warm`` for the first), so a revert's correction is the one it went back to."""
    from softarm.ilc.storage import read_records

    recs = read_records(learn_dir / "manifest.jsonl")
    out: list[tuple[int, dict[str, np.ndarray]]] = []
    for k in range(1, len(recs) + 1):
        if not recs[k - 1]["valid"] or recs[k - 1].get("failed"):
            continue
        if k == 1:
            out.append((1, {a: np.asarray(v, dtype=float) for a, v in warm.items()}))
            continue
        prev = recs[k - 2]
        state = read_json(learn_dir / prev["state"], expect_sha256=prev["sha256"])
        out.append((k, {a: np.asarray(state["correction"][a], dtype=float) for a in warm}))
    return len(recs), out


def last_good_correction(
    learn_dir: Path, warm: Mapping[str, np.ndarray]
) -> tuple[int, dict[str, np.ndarray]] | None:
    """(trial number, correction [rad]) of the last trial of the driver's run in ``learn_dir``
    that was valid and not measured as failed (None: there is none), for the axes of ``warm``."""
    runs = _trial_corrections(learn_dir, warm)[1]
    return runs[-1] if runs else None


def _landing_json(landings: Mapping[int, kl.Landing | None]) -> dict[str, Any]:
    """Per driver trial (iteration + 1): the measured landing [m] (None: not measured)."""
    return {str(k): None if w is None else w.__dict__ for k, w in landings.items()}


def _landing_choice(
    learn_dir: Path,
    st: Any,
    driver: LearningDriver,
    warm: Mapping[str, np.ndarray],
    landings: Mapping[int, kl.Landing | None],
    cfg: Any,
) -> tuple[int | None, dict[str, np.ndarray], str]:
    """(trial, correction [rad], rule) of :func:`softarm.tasks.keep_landing.choose` over the
    driver's judged trials; the driver's own best correction when it chooses that trial.
    ``last`` (the latest landing of the last half rather than the lowest norm): ``joint_keep``
    'last_landing', or 'auto' with the decreasing step."""
    scores = {r["trial"]: r["score"] for r in st.history if r.get("score") is not None}
    ppc = cfg.pick_and_place
    last = ppc.joint_keep == "last_landing" or (
        ppc.joint_keep == "auto" and ppc.joint_step_decay_start is not None
    )
    k, rule = kl.choose(scores, landings, ppc.eject_landing_target_m, st.best_trial, last)
    if k is None or k == st.best_trial:
        return st.best_trial, driver.best_correction, rule
    runs = dict(_trial_corrections(learn_dir, warm)[1])
    if k not in runs:  # not a trial that ran a kept correction: the driver's best
        return st.best_trial, driver.best_correction, "best"
    return k, runs[k], rule


def keeps_mean(rule: str, mass_unknown: bool) -> bool:
    """Whether the trials use the mean of the last half's corrections
    (:func:`mean_good_correction`) rather than the driver's best: ``pick_and_place.joint_keep``
    'mean_last_half', or 'auto' with an object of unknown mass.

    The best (lowest error norm) judges tracking only; on the mocap100hz-10ms arm at seed 0 it
    kept the one iteration that landed out of the box (2/30 trials; with the mean, 30/30), while
    on the default arm the mean costs (E) accuracy (worst α 0.73° against 0.60°), so 'auto'
    keeps, for a known object, an iteration judged by its measured landing
    (:func:`_landing_choice`, :mod:`softarm.tasks.keep_landing`): with the decreasing step
    (``pick_and_place.joint_step_decay_start``) the last one that lands among the last half,
    with full steps the lowest norm of those that land.
    """
    return rule == "mean_last_half" or (rule == "auto" and mass_unknown)


def mean_good_correction(
    learn_dir: Path, warm: Mapping[str, np.ndarray]
) -> tuple[int, dict[str, np.ndarray]] | None:
    r"""(last trial number, correction [rad]): the mean of the corrections that the valid, not
    failed trials of the last half of the driver's run in ``learn_dir`` ran (None: there is
    none; the last good one if none is in the last half).

    With a new object every iteration, the error each update sees carries that object's own,
    non-repetitive part, so the iterates fluctuate about the fixed point of the mass-averaged
    problem. Their mean over the last half, :math:`\bar u = \frac{1}{|K|}\sum_{k\in K} u^k`
    (iterate averaging, Polyak and Juditsky 1992), estimates that fixed point with about 1/|K|
    of one iterate's variance, where a single iterate (the last, or the lowest norm) carries the
    part of the last objects it learnt from.
    """
    n, runs = _trial_corrections(learn_dir, warm)
    half = [(k, u) for k, u in runs if k > n // 2] or runs[-1:]
    if not half:
        return None
    return half[-1][0], {a: np.mean([u[a] for _, u in half], axis=0) for a in warm}


def _initial_correction(
    cycle: cy.Cycle,
    sources: Mapping[str, cy.PhaseSource] | None,
    initial: Mapping[str, np.ndarray] | None,
    blend: int,
) -> dict[str, np.ndarray]:
    """``initial`` (checked against the cycle's length) or the warm start from ``sources``."""
    n = cycle.trajectory.n_samples
    if initial is not None:
        warm: dict[str, np.ndarray] = {a: np.asarray(initial[a], dtype=float) for a in AXES}
        if any(warm[a].size != n for a in AXES):
            raise ValueError(f"initial correction: expected {n} samples per axis")
        return warm
    if sources is None:
        raise ValueError("joint_learning: give the phase sources or an initial correction")
    return cy.warm_start(cycle, sources, blend, AXES)


def _joint_metrics(
    st: Any, records: list[dict[str, Any]], traj: Any, warm: bool, cert: dict[str, Any]
) -> dict[str, Any]:
    """``RUN/joint/metrics.json``: learning curves, (E) errors per iteration, certificate."""
    return {
        "iterations": len(st.history) - 1,
        "horizon_samples": traj.n_samples,
        "preroll_samples": lt.preroll_samples(traj),
        **pp.learning_curves(st.history),
        "eject_max_error_deg": [r["eject_max_error_deg"] for r in records],
        "best_trial": st.best_trial,
        "skipped_trials": st.n_invalid,
        "reverts": st.n_reverts,
        "initial": "phases warm start" if warm else "given correction (resampled)",
        "certificate": cert,
        "paper": {"iterations": 33, "eject_max_error_deg": {"alpha": 0.5, "beta": 0.5}},
    }


def learnt_correction(run_dir: Path) -> dict[str, np.ndarray]:
    """The correction saved by :func:`joint_learning` [rad]."""
    data = read_json(run_dir / "learnt_correction.json")
    return {a: np.asarray(data[a], dtype=float) for a in AXES}


def cycle_spans(cycle: cy.Cycle) -> dict[str, tuple[float, float]]:
    """(t_start, t_end) [s] of the groups I, II, E, III from the start of the cycle."""
    t = cycle.trajectory
    cut = max(lt.preroll_samples(t) - 1, 0)
    return {
        g: ((t.phase(g).start - 1 - cut) * t.dt_s, (t.phase(g).stop - 1 - cut) * t.dt_s)
        for g in cy.GROUPS
    }


def joint_figures(run_dir: Path, cycle: cy.Cycle, metrics: Mapping[str, Any]) -> None:
    """``figures/cycle.png`` (paper Fig. 10) and ``figures/convergence.png``."""
    from softarm.plots import save_figure
    from softarm.tasks import pick_place_plots as pl

    warm_p, final_p = run_dir / "warm_start_cycle.h5", run_dir / "final_cycle.h5"
    if warm_p.is_file() and final_p.is_file():
        final_it = metrics["iterations"]
        fig = pl.cycle_figure(
            load_signals(warm_p),
            load_signals(final_p),
            cycle_spans(cycle),
            ("iteration 0 (warm start)", f"iteration {final_it} (joint learning)"),
            "Pick-and-place cycle on the twin: warm start vs joint learning (cf. paper Fig. 10)",
        )
        save_figure(fig, run_dir / "figures" / "cycle.png")
    fig = pl.convergence_figure(
        metrics["rms_error_deg"], metrics["max_error_deg"], "Joint learning over the cycle"
    )
    save_figure(fig, run_dir / "figures" / "convergence.png")


def trials_stage(
    manifest: Path,
    trial: pp.CycleTrial,
    correction: Mapping[str, np.ndarray] | None,
    n_trials: int,
    first_index: int,
    progress: Progress | None = None,
    signals_dir: Path | None = None,
    on_record: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """N consecutive trials (resumable, one manifest line each); zero correction if None;
    each trial's signals into ``signals_dir`` if given (``run_trials`` of
    :mod:`softarm.tasks.cycle_trial`); ``on_record`` is given each new trial's record."""
    n = trial.cycle.trajectory.n_samples
    corr: dict[str, np.ndarray] = (
        {a: np.zeros(n) for a in AXES} if correction is None else dict(correction)
    )
    count = [len([r for r in read_manifest(manifest) if "trial" in r])]

    def tick(rec: dict[str, Any]) -> None:
        if on_record is not None:
            on_record(rec)
        count[0] += 1
        if progress is not None:
            progress(count[0], n_trials)

    manifest.parent.mkdir(parents=True, exist_ok=True)
    return pp.run_trials(trial, corr, n_trials, first_index, manifest, tick, signals_dir)


def run_metrics(
    run_dir: Path, cycle: cy.Cycle, n_trials: int, stage_seconds: Mapping[str, float],
    limit_bar: float | None = None,
) -> dict[str, Any]:  # fmt: skip
    """``RUN/metrics.json`` from the stage outputs (keys listed in the module of the command).

    ``successes``, ``failures`` (by cause) and the per-iteration ``learning.success`` are the
    experiment's score: the twin's judgement, the simulator's verdict, which the stack never
    reads (``score_source``). ``eject_max_error_deg`` is the worst over the successful trials;
    ``eject_max_error_deg_all_trials`` the worst over all of them. ``pressure``: the highest
    setpoint and the samples cut by the clip to ``limit_bar`` (``safety.max_pressure_bar``) over
    the joint iterations, the trials and the iteration-0 trials
    (:func:`softarm.tasks.pick_and_place.pressure_summary`).
    """
    joint = read_json(run_dir / "joint" / "metrics.json")
    joint_it = run_dir / "joint" / "iterations.jsonl"
    rec = [r for r in read_manifest(run_dir / "trials" / "manifest.jsonl") if "trial" in r]
    rec0 = [r for r in read_manifest(run_dir / "iteration0" / "manifest.jsonl") if "trial" in r]
    s, s0 = pp.summarize(rec[:n_trials]), pp.summarize(rec0)
    none = {a: None for a in AXES}
    worst = s["eject_max_error_deg_worst"] or none
    sources = sorted({str(r.get("score_source")) for r in rec[:n_trials] if r.get("score_source")})
    return {
        "trials": s["trials"],
        "successes": s["successes"],
        "failures": s["failures"],
        "score_source": sources[0] if len(sources) == 1 else sources or None,
        "max_consecutive_successes": s["max_consecutive_successes"],
        "cycle_time_s": cycle.timing.cycle_s,
        "pipeline_seconds": float(sum(stage_seconds.values())),
        "stage_seconds": dict(stage_seconds),
        "learning": {
            "iterations": joint["iterations"],
            "rms_error_deg": joint["rms_error_deg"],
            "max_error_deg": joint["max_error_deg"],
            "success": joint["success"],
        },
        "eject_max_error_deg": worst,
        "eject_max_error_deg_definition": (
            "worst over the successful trials of max |SP - measured| over the (E) phase samples"
        ),
        "eject_max_error_deg_all_trials": s["eject_max_error_deg_worst_all_trials"] or none,
        "eject_max_error_deg_mean": s["eject_max_error_deg_mean"],
        "post_eject_max_error_deg": s["post_eject_max_error_deg_worst"],
        "post_eject_max_error_deg_all_trials": s["post_eject_max_error_deg_worst_all_trials"],
        "return_max_error_deg": s["return_max_error_deg_worst"],
        "return_max_error_deg_mean": s["return_max_error_deg_mean"],
        "pressure": {  # the commanded setpoints against the pressure limit, every cycle run
            "limit_bar": limit_bar,
            "joint_iterations": pp.pressure_summary(read_manifest(joint_it)),
            "trials": pp.pressure_summary(rec[:n_trials]),
            "iteration0": pp.pressure_summary(rec0),
        },
        "iteration0_success_rate": s0["success_rate"],
        "iteration0": {k: s0[k] for k in ("trials", "successes", "failures")},
        "warm_start": {
            "success": joint["success"][0] if joint["success"] else None,
            "eject_max_error_deg": (
                joint["eject_max_error_deg"][0] if joint["eject_max_error_deg"] else None
            ),
        },
        "paper": pp.PAPER,
        "paper_vs_measured": {
            "consecutive_successes": [pp.PAPER["successes"], s["max_consecutive_successes"]],
            "eject_max_error_deg_alpha": [0.5, worst.get("alpha")],
            "eject_max_error_deg_beta": [0.5, worst.get("beta")],
            "cycle_time_s": [2.78, cycle.timing.cycle_s],
            "joint_iterations": [33, joint["iterations"]],
        },
    }
