r"""Generic learning driver: trial → error → update, with the safety and durability rules R9/R10.

One *trial* applies the current correction :math:`u^j` (per axis, lifted, [rad]) through
``trial_fn`` — a nominal simulation, a perturbed one or the real arm — and receives the measured
lifted outputs :math:`\hat y^j` (window :math:`y_1..y_N`, see :mod:`softarm.ilc.lifted`). The
error is :math:`e^j = y_{SP} - \hat y^j` and the next correction is
``clip(solver.update(u^j, e^j), -bound, bound)``.

Rules
-----
* The certificate (:mod:`softarm.ilc.certificate`) must pass (ρ < 1 on every plant) before the
  first trial, unless ``override_certificate=True``; otherwise :class:`CertificateError`.
* A trial with ``valid=False``, non-finite unmasked outputs or more than
  ``max_masked_fraction`` masked samples is skipped: no update, counted, the same correction is
  retried. Masked samples (``mask`` False) carry no learning signal (their error is set to 0) and
  are excluded from the metrics.
* A lost frame (a masked run that starts after the first sample) is followed by the feedback
  loop's reaction to the held angle the controller used, a real but non-repetitive transient of
  the arm (on the twin a single lost frame during the carry moved α by 6.4° and β by 3.6°). With
  a ``kick_model`` (:class:`~softarm.ilc.dropout.KickModel`) the driver predicts that reaction
  from the nominal closed loop and the measured neighbours of the lost frame and gives no
  learning signal (error set to 0) to the samples where it exceeds the trial's own error level
  (:func:`~softarm.ilc.dropout.kick_guard`, equations there): the next correction does not learn
  the transient, and a slow loop, whose predicted kick is small, loses little signal. The
  learning of a phase passes :func:`softarm.tasks.learning.kick_model`. The fixed
  ``dropout_guard_samples`` = K > 0 masks the K samples after each lost frame instead (0, the
  default: off). Guarded samples stay in the metrics (the error the arm had); each record holds
  their number and the threshold per axis (``guarded_samples``, ``guard_threshold_deg``).
* Judging and keeping the best: each valid trial is scored by what the stack measured — the
  trial's own ``score`` when it gives one (e.g. errors in the phases that matter, grip events),
  else the norm of its error; a trial the stack measured as failed (``failed``, e.g. a missed
  pick) is never the best and counts as worse. The best-scored correction so far is kept
  (:attr:`LearningDriver.best_correction`, the one to use afterwards). A trial scoring above
  ``growth_limit`` (10 %) times the last one — or, with ``best_growth_limit``, above that factor
  times the *best* (a slow drift) — in ``growth_patience`` (2) consecutive valid trials makes
  the next correction the best one, and :math:`W_{\Delta u}` is multiplied by
  ``du_scale_factor`` (solvers refactored, at most ``max_du_scale``). Judging against the best
  with a tight factor freezes the learning near the non-repetitive floor (measured on the joint
  learning: 11 reverts in 33 iterations, 34 of 50 trials), so it is off by default (the joint
  learning's ``pick_and_place.joint_best_growth_limit``). The pick-and-place pipeline chooses
  the correction its trials keep from the driver's judged trials afterwards, also by where each
  iteration's object was measured to land (:mod:`softarm.tasks.keep_landing`); the driver's
  best stays the one its reverts return to. An invalid trial spoiled by its command
  (``command_fault``: a protective stop, a lost load) is skipped and also returns to the best
  correction with the same raise of :math:`W_{\Delta u}`: retried unchanged, the correction
  that caused it repeats it (on the twin with 30 % more actuation gain and 45° of margin, five
  stops in a row aborted the carry's learning, and five lost loads the joint learning).
* Trial index: the driver calls ``trial_fn(correction, index)`` with
  ``index = index_offset + trial`` (the backend's reset uses it for its disturbances).
* Constraints: with a ``constrained`` update (:mod:`softarm.ilc.constrained`) and a trial that
  reports its ``actuation``, the update is the constrained minimiser (the closed form when no
  limit would be hit); the record holds what the QP did.
* Lifted-model correction: with a ``lifted_model`` (:class:`~softarm.ilc.broyden.LiftedModelUpdate`,
  ``learning.lifted_model_update = broyden``) every valid trial corrects the lifted model from
  the pair of the last two trials (their corrections, errors and usable samples) and the update
  (closed form and constrained) uses the corrected model; its state is saved with the rest.
* After every trial the learning state is written atomically to ``states/trial_NNNNN.json`` and a
  line with its checksum is appended to ``manifest.jsonl``. ``resume=True`` restarts from the
  state of the last complete manifest line: a trial killed before its line was written is run
  again, a completed one never.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from softarm.ilc.broyden import LiftedModelUpdate
from softarm.ilc.certificate import Certificate, CertificateError
from softarm.ilc.constrained import ConstrainedSolveError, ConstrainedStep
from softarm.ilc.dropout import KickModel
from softarm.ilc.norm_optimal import ILCSolver
from softarm.ilc.storage import (
    StorageError,
    append_record,
    atomic_write_json,
    dumps,
    read_json,
    read_records,
    sha256,
    truncate_fragment,
)
from softarm.ilc.weights import ILCWeights

FloatArray = npt.NDArray[np.float64]
MANIFEST = "manifest.jsonl"
STATES = "states"
RUN_INFO = "driver.json"


class RunDirectoryExists(FileExistsError):
    """The run directory already holds a learning run and neither resume nor force was given."""


class LearningAborted(RuntimeError):
    """Too many consecutive bad trials; the state up to the last trial is saved."""


@dataclass(frozen=True)
class TrialOutcome:
    r"""Result of one trial as seen by the learning.

    Attributes
    ----------
    outputs : mapping axis -> ndarray
        Measured lifted outputs [rad] on the learning grid (length N per axis).
    valid : bool
        False for a trial that must not drive learning (protective stop, dropout, ...).
    mask : mapping axis -> bool ndarray, optional
        True where a sample is usable (False e.g. in saturation or a motion-capture dropout).
    info : mapping
        JSON-serialisable notes stored in the manifest (e.g. the reason for ``valid=False``).
    actuation : mapping axis -> ndarray, optional
        Controller output Δp [bar] at samples 0..N-1 (for the constrained update).
    score : float, optional
        The trial's own figure of merit from what the stack measured (lower is better); the
        driver judges the trial by it instead of the error norm.
    failed : bool
        The trial failed by the stack's own measure (e.g. a missed pick, whose mask leaves only
        phase I): it still drives the update, but it is never the best and counts as worse.
    fed : mapping axis -> ndarray, optional
        The angle fed to the controller on each lifted output sample [rad] (the model's
        prediction on a lost frame, :mod:`softarm.control.predictor`), for the lost-frame
        guard (:mod:`softarm.ilc.dropout`); None: the stale hold is assumed.
    command_fault : bool
        The command spoiled the trial (the backend's protective stop, a lost load). With
        ``valid`` False the trial is skipped as any invalid one, and the driver also returns to
        the best correction with :math:`W_{\Delta u}` raised (the same correction would repeat
        it); a fault at the best is only skipped. Faults alternating with valid trials at the
        best are bounded by ``n_trials`` and ``max_du_scale``, not by
        ``max_consecutive_invalid``.
    """

    outputs: Mapping[str, npt.ArrayLike]
    valid: bool = True
    mask: Mapping[str, npt.ArrayLike] | None = None
    info: Mapping[str, Any] = field(default_factory=dict)
    actuation: Mapping[str, npt.ArrayLike] | None = None
    score: float | None = None
    failed: bool = False
    fed: Mapping[str, npt.ArrayLike] | None = None
    command_fault: bool = False


@dataclass(frozen=True)
class AxisProblem:
    """Learning problem of one axis: lifted reference :math:`y_{SP}` [rad] and its solver."""

    reference: FloatArray
    solver: ILCSolver


@dataclass(frozen=True)
class DriverConfig:
    r"""Driver settings (all validated on construction).

    Attributes
    ----------
    n_trials : int
        Trials to run in total (including skipped ones).
    correction_bound : float
        Clamp of every correction sample, :math:`|u_k| \le` bound [rad].
    growth_limit : float
        Factor counted as growth of the error norm (1.10 = +10 %).
    growth_patience : int
        Consecutive growths that trigger a revert.
    du_scale_factor : float
        Factor (> 1) applied to :math:`W_{\Delta u}` on a revert.
    max_masked_fraction : float
        Fraction of masked samples above which a trial is treated as invalid.
    max_consecutive_invalid : int
        Consecutive bad trials after which :class:`LearningAborted` is raised.
    max_du_scale : float
        Largest factor on :math:`W_{\Delta u}` the reverts may reach.
    best_growth_limit : float or None
        Also count a trial as worse when it scores above this factor × the best score (a slow
        drift); None: off. Set it well above the trial-to-trial spread of the score: near the
        non-repetitive floor a lucky best trial would otherwise freeze the learning.
    dropout_guard_samples : int
        Fixed number of samples after each lost frame (a masked run not at the start) without
        learning signal (0: off); the stack sizes the guard by the predicted kick instead
        (``kick_model`` of :class:`LearningDriver`, see the module docstring).
    step_decay_start : int or None
        First trial index :math:`j_0` (0-based) from which the update is a decreasing step
        toward the solver's correction (see :func:`step_size`); None (default): full steps.
    step_decay_trials : float
        :math:`n_0` of :func:`step_size` (> 0): the number of trials over which the step halves.
    """

    n_trials: int
    correction_bound: float = float(np.radians(30.0))
    growth_limit: float = 1.10
    growth_patience: int = 2
    du_scale_factor: float = 4.0
    max_masked_fraction: float = 0.2
    max_consecutive_invalid: int = 5
    max_du_scale: float = 256.0
    best_growth_limit: float | None = None
    dropout_guard_samples: int = 0
    step_decay_start: int | None = None
    step_decay_trials: float = 2.0

    def __post_init__(self) -> None:
        checks = {
            "n_trials": self.n_trials >= 1,
            "correction_bound": self.correction_bound > 0,
            "growth_limit": self.growth_limit >= 1.0,
            "growth_patience": self.growth_patience >= 1,
            "du_scale_factor": self.du_scale_factor > 1.0,
            "max_masked_fraction": 0.0 <= self.max_masked_fraction < 1.0,
            "max_consecutive_invalid": self.max_consecutive_invalid >= 1,
            "max_du_scale": self.max_du_scale >= 1.0,
            "best_growth_limit": self.best_growth_limit is None or self.best_growth_limit > 1.0,
            "dropout_guard_samples": self.dropout_guard_samples >= 0,
            "step_decay_start": self.step_decay_start is None or self.step_decay_start >= 0,
            "step_decay_trials": self.step_decay_trials > 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"DriverConfig.{name} out of range: {getattr(self, name)!r}")


def step_size(trial: int, start: int | None, n0: float) -> float:
    r"""Step :math:`\gamma_j` of trial :math:`j` (0-based) toward the solver's correction
    :math:`u^*`, :math:`u^{j+1} = u^j + \gamma_j (u^* - u^j)`:

    .. math:: \gamma_j = 1 \; (j < j_0), \qquad \gamma_j = \frac{n_0}{n_0 + j - j_0 + 1}
              \; (j \ge j_0).

    A Robbins–Monro step (Σγ = ∞, Σγ² < ∞): the part of each trial's error that does not repeat
    (measurement noise, the ejection's and the vacuum's spread) enters the correction with weight
    γ_j, so from :math:`j_0` on the correction averages it out instead of copying the last trial's,
    while the repetitive error is still driven to the fixed point. With a monotone certificate,
    :math:`\bar\sigma(I - L G) = s < 1`, the damped map :math:`(1 - \gamma) I + \gamma (I - L G)`
    has :math:`\bar\sigma \le 1 - \gamma (1 - s) < 1`: still monotone, only slower; a constrained
    step stays feasible (a convex combination of two feasible corrections).
    """
    if start is None or trial < start:
        return 1.0
    return n0 / (n0 + trial - start + 1)


@dataclass
class LearningState:
    """Everything needed to continue learning; saved after every trial."""

    trial: int
    correction: dict[str, list[float]]
    best_correction: dict[str, list[float]]
    best_norm: float | None = None  # best score (see LearningDriver._score)
    best_trial: int | None = None
    du_scale: float = 1.0
    growth_count: int = 0
    last_norm: float | None = None
    n_invalid: int = 0
    consecutive_invalid: int = 0
    n_reverts: int = 0
    history: list[dict[str, Any]] = field(default_factory=list)
    lifted_model: dict[str, Any] | None = None  # LiftedModelUpdate.state()

    def correction_arrays(self) -> dict[str, FloatArray]:
        """Current correction as arrays."""
        return {k: np.asarray(v, dtype=float) for k, v in self.correction.items()}


TrialFn = Callable[[dict[str, FloatArray], int], TrialOutcome]


class ConstrainedLike(Protocol):
    """What the driver needs from :class:`~softarm.ilc.constrained.ConstrainedNormOptimalILC`."""

    def update(
        self,
        u: Mapping[str, FloatArray],
        e: Mapping[str, FloatArray],
        actuation: Mapping[str, npt.ArrayLike],
        weights: Mapping[str, ILCWeights],
        *,
        bound: float | None = None,
        candidate: Mapping[str, FloatArray] | None = None,
        closed: Mapping[str, Any] | None = None,
    ) -> ConstrainedStep: ...


def dropout_guard(ok: npt.NDArray[np.bool_], k: int) -> npt.NDArray[np.bool_]:
    """``ok`` with the ``k`` samples after each masked run that starts after sample 0 (a lost
    frame, not the masked start of a task) also False: where the error may drive learning."""
    out = ok.copy()
    if k <= 0:
        return out
    bad = ~ok
    ends = np.nonzero(bad[:-1] & ~bad[1:])[0] + 1  # first good sample after a masked run
    starts = np.nonzero(~bad[:-1] & bad[1:])[0] + 1  # first masked sample after a good one
    for end in ends:
        if np.any(starts < end):  # the run began after sample 0: a dropout
            out[end : end + k] = False
    return out


class LearningDriver:
    """Run norm-optimal learning trials durably.

    Parameters
    ----------
    axes : mapping axis -> AxisProblem
        Independent per-axis problems (α and β are decoupled).
    trial_fn : callable
        ``trial_fn(correction, index) -> TrialOutcome`` with ``correction[axis]`` the lifted
        correction and ``index`` the trial index (``index_offset`` + trials run so far).
    run_dir : path
        Directory for ``driver.json``, ``manifest.jsonl`` and ``states/``.
    config : DriverConfig
        Settings.
    certificate : Certificate or mapping axis -> Certificate or None
        Certificate(s) checked before learning; None requires ``override_certificate``.
    override_certificate : bool
        Learn even if the certificate fails or is missing (recorded in ``driver.json``).
    resume : bool
        Continue from the last complete manifest line.
    force : bool
        Discard an existing run in ``run_dir`` (only the driver's own files).
    initial_correction : mapping axis -> ndarray, optional
        Warm start :math:`u^0` (default zero).
    index_offset : int
        Index of the first trial handed to ``trial_fn``.
    constrained : ConstrainedLike, optional
        Constrained update of all axes (used when the trial reports its actuation).
    kick_model : KickModel, optional
        Nominal loop per axis for the lost-frame guard (see the module docstring); None: only
        ``config.dropout_guard_samples``.
    lifted_model : LiftedModelUpdate, optional
        Correction of the lifted model from the trials (module docstring); None: the nominal.
    """

    def __init__(
        self,
        axes: Mapping[str, AxisProblem],
        trial_fn: TrialFn,
        run_dir: str | Path,
        config: DriverConfig,
        certificate: Certificate | Mapping[str, Certificate] | None,
        *,
        override_certificate: bool = False,
        resume: bool = False,
        force: bool = False,
        initial_correction: Mapping[str, npt.ArrayLike] | None = None,
        index_offset: int = 0,
        constrained: ConstrainedLike | None = None,
        kick_model: KickModel | None = None,
        lifted_model: LiftedModelUpdate | None = None,
    ) -> None:
        if not axes:
            raise ValueError("at least one axis is required")
        self._axes = dict(axes)
        self._base = {k: p.solver for k, p in self._axes.items()}
        self._solvers = dict(self._base)
        for k, p in self._axes.items():
            if np.asarray(p.reference).shape != (p.solver.n,):
                raise ValueError(f"reference of axis {k!r} must have length {p.solver.n}")
        self._trial_fn = trial_fn
        self.index_offset = int(index_offset)
        self._constrained = constrained
        self._kick = kick_model
        self._lifted = lifted_model
        self._keep: dict[str, npt.NDArray[np.bool_]] = {}
        self._dir = Path(run_dir)
        self._cfg = config
        self._check_certificate(certificate, override_certificate)
        self._info = self._run_info(override_certificate)
        self.state = self._open(resume, force, initial_correction)
        if self._lifted is not None:
            self._lifted.load(self.state.lifted_model)
        self._refactor()

    # -- setup ---------------------------------------------------------------------------------
    def _check_certificate(
        self, cert: Certificate | Mapping[str, Certificate] | None, override: bool
    ) -> None:
        self._cert_summary: dict[str, Any] | None = None
        if cert is None:
            if not override:
                raise CertificateError("no certificate given; pass one or override_certificate")
            return
        certs = {"all": cert} if isinstance(cert, Certificate) else dict(cert)
        self._cert_summary = {k: c.summary() for k, c in certs.items()}
        if not override:
            for c in certs.values():
                c.require()

    def _run_info(self, override: bool) -> dict[str, Any]:
        return {
            "axes": {
                k: {
                    "n": p.solver.n,
                    "reference_sha256": sha256(dumps(list(map(float, p.reference)))),
                }
                for k, p in self._axes.items()
            },
            "config": asdict(self._cfg),
            "certificate": self._cert_summary,
            "override_certificate": override,
        }

    def _open(
        self, resume: bool, force: bool, init: Mapping[str, npt.ArrayLike] | None
    ) -> LearningState:
        manifest = self._dir / MANIFEST
        exists = manifest.exists() or (self._dir / RUN_INFO).exists()
        if exists and resume:
            restored = self._restore()
            if restored is not None:
                return restored
        elif exists and not force:
            raise RunDirectoryExists(
                f"{self._dir} already holds a learning run; use resume or force"
            )
        elif exists:
            for name in (MANIFEST, RUN_INFO):
                (self._dir / name).unlink(missing_ok=True)
            shutil.rmtree(self._dir / STATES, ignore_errors=True)
        self._dir.mkdir(parents=True, exist_ok=True)
        atomic_write_json(self._dir / RUN_INFO, self._info)
        u0: dict[str, list[float]] = {}
        for k, p in self._axes.items():
            v = np.zeros(p.solver.n) if init is None else np.asarray(init[k], dtype=float)
            if v.shape != (p.solver.n,) or not np.all(np.isfinite(v)):
                raise ValueError(
                    f"initial correction of axis {k!r} must be finite, length {p.solver.n}"
                )
            u0[k] = self._clamp(v).tolist()
        return LearningState(0, u0, {k: list(v) for k, v in u0.items()})

    def _restore(self) -> LearningState | None:
        """State of the last complete manifest line; None if no trial completed."""
        saved = read_json(self._dir / RUN_INFO)
        if saved["axes"] != self._info["axes"]:
            raise StorageError(f"{self._dir}: axes or references differ from the saved run")
        truncate_fragment(self._dir / MANIFEST)
        records = read_records(self._dir / MANIFEST)
        for i, rec in enumerate(records):
            if rec.get("trial") != i + 1:
                raise StorageError(
                    f"{self._dir / MANIFEST}: line {i + 1} has trial {rec.get('trial')}"
                )
        if not records:
            return None
        last = records[-1]
        data = read_json(self._dir / last["state"], expect_sha256=last["sha256"])
        return LearningState(**data)

    def _refactor(self) -> None:
        r"""Solvers for the current :math:`W_{\Delta u}` scale (always from the base weights)."""
        s = self.state.du_scale
        self._solvers = {
            k: b if s == 1.0 else b.with_weights(b.weights.with_du_scale(s))
            for k, b in self._base.items()
        }

    def _clamp(self, u: FloatArray) -> FloatArray:
        b = self._cfg.correction_bound
        return np.clip(u, -b, b)

    # -- one trial -----------------------------------------------------------------------------
    def _errors(self, out: TrialOutcome) -> tuple[dict[str, FloatArray], dict[str, Any]] | str:
        """Per-axis lifted errors (masked samples zeroed) and metrics, or a skip reason."""
        if not out.valid:
            return "trial reported invalid"
        errors: dict[str, FloatArray] = {}
        metrics: dict[str, Any] = {}
        for k, p in self._axes.items():
            if k not in out.outputs:
                return f"no output for axis {k}"
            y = np.asarray(out.outputs[k], dtype=float)
            if y.shape != (p.solver.n,):
                return f"output of axis {k} has shape {y.shape}, expected ({p.solver.n},)"
            ok = np.ones(y.shape, bool)
            if out.mask is not None and k in out.mask:
                ok = np.asarray(out.mask[k], dtype=bool).reshape(y.shape)
            frac = 1.0 - float(ok.mean())
            if frac > self._cfg.max_masked_fraction:
                return f"axis {k}: {frac:.0%} of samples masked"
            if not np.all(np.isfinite(y[ok])):
                return f"axis {k}: non-finite unmasked output"
            e = np.where(ok, p.reference - np.where(ok, y, 0.0), 0.0)
            keep = dropout_guard(ok, self._cfg.dropout_guard_samples)
            theta = 0.0
            if self._kick is not None:
                fed = None if out.fed is None or k not in out.fed else out.fed[k]
                kept, theta = self._kick.guard(k, ok, np.where(ok, y, 0.0), e, fed)
                keep &= kept
            errors[k] = np.where(keep, e, 0.0)
            self._keep[k] = keep
            e_deg = np.degrees(e[ok])
            metrics[k] = {
                "rms_deg": float(np.sqrt(np.mean(e_deg**2))),
                "max_deg": float(np.max(np.abs(e_deg))),
                "masked_fraction": frac,
                "guarded_samples": int(np.sum(ok & ~keep)),
                "guard_threshold_deg": float(np.degrees(theta)),
            }
        return errors, metrics

    def _judge(self, score: float | None, u: Mapping[str, FloatArray]) -> bool:
        """Keep the best; True when the patience for worse trials ran out.

        Worse: above ``growth_limit`` × the last score, or, with ``best_growth_limit``, above
        that factor × the best score (a slow drift away from the best); a failed trial
        (``score`` None) is always worse, never the best, and leaves the last score as it was.
        """
        st, cfg = self.state, self._cfg
        if score is None:
            st.growth_count += 1
            return st.growth_count >= cfg.growth_patience
        if st.best_norm is None or score < st.best_norm:
            st.best_norm, st.best_trial = score, st.trial + 1
            st.best_correction = {k: v.tolist() for k, v in u.items()}
        worse = st.last_norm is not None and score > cfg.growth_limit * st.last_norm
        if cfg.best_growth_limit is not None:
            worse = worse or score > cfg.best_growth_limit * st.best_norm
        st.growth_count = st.growth_count + 1 if worse else 0
        st.last_norm = score
        return st.growth_count >= cfg.growth_patience

    def _next(
        self, u: dict[str, FloatArray], errors: dict[str, FloatArray], out: TrialOutcome
    ) -> tuple[dict[str, FloatArray], dict[str, Any]]:
        """Next correction (closed form, or the constrained minimiser) and notes for the record."""
        bound = self._cfg.correction_bound
        solvers: Mapping[str, Any] = self._solvers
        if self._lifted is not None:
            solvers = {k: self._lifted.solver(k, s.weights) for k, s in self._solvers.items()}
        unc = {k: solvers[k].update(u[k], errors[k]) for k in u}
        if self._constrained is None:
            return {k: self._clamp(v) for k, v in unc.items()}, {}
        if out.actuation is None:
            return {k: self._clamp(v) for k, v in unc.items()}, {
                "constraints": {"status": "no actuation reported: unconstrained update"}
            }
        weights = {k: s.weights for k, s in self._solvers.items()}
        try:
            res = self._constrained.update(
                u, errors, out.actuation, weights, bound=bound, candidate=unc,
                closed=None if self._lifted is None else solvers,
            )  # fmt: skip
        except ConstrainedSolveError as exc:  # keep the correction rather than violate limits
            return {k: v.copy() for k, v in u.items()}, {"constraints": {"status": str(exc)}}
        return {k: self._clamp(v) for k, v in res.corrections.items()}, {
            "constraints": res.record()
        }

    def _revert(self) -> None:
        r"""The next correction is the best one, with :math:`W_{\Delta u}` raised."""
        st = self.state
        st.correction = {k: list(v) for k, v in st.best_correction.items()}
        st.du_scale = min(st.du_scale * self._cfg.du_scale_factor, self._cfg.max_du_scale)
        st.growth_count, st.last_norm = 0, None
        st.n_reverts += 1
        self._refactor()

    def _at_best(self, u: Mapping[str, FloatArray]) -> bool:
        best = self.state.best_correction
        return all(k in best and np.array_equal(np.asarray(best[k]), v) for k, v in u.items())

    def step(self) -> dict[str, Any]:
        """Run one trial, update, save; returns the trial's manifest record."""
        st = self.state
        u = st.correction_arrays()
        index = self.index_offset + st.trial
        outcome = self._trial_fn({k: v.copy() for k, v in u.items()}, index)
        res = self._errors(outcome)
        rec: dict[str, Any] = {"trial": st.trial + 1, "index": index, "du_scale": st.du_scale}
        if isinstance(res, str):
            st.n_invalid += 1
            st.consecutive_invalid += 1
            rec |= {"valid": False, "action": "skip", "reason": res}
            if outcome.command_fault and st.best_norm is not None and not self._at_best(u):
                self._revert()  # spoiled by the command: the same correction would repeat it
                rec["action"] = "revert"
        else:
            errors, metrics = res
            st.consecutive_invalid = 0
            norm = float(np.sqrt(sum(float(e @ e) for e in errors.values())))
            score = norm if outcome.score is None else float(outcome.score)
            judged = None if outcome.failed or not np.isfinite(score) else score
            rec |= {"valid": True, "error_norm": norm, "score": judged, "axes": metrics}
            if self._lifted is not None:
                weights = {k: s.weights for k, s in self._solvers.items()}
                rec["lifted_model"] = self._lifted.observe(u, errors, self._keep, weights)
                st.lifted_model = self._lifted.state()
            if judged is None:
                rec["failed"] = True
            if self._judge(judged, u):
                self._revert()
                rec["action"] = "revert"
            else:
                nxt, notes = self._next(u, errors, outcome)
                gamma = step_size(st.trial, self._cfg.step_decay_start, self._cfg.step_decay_trials)
                if gamma < 1.0:
                    nxt = {k: u[k] + gamma * (v - u[k]) for k, v in nxt.items()}
                rec |= notes | {"step": gamma}
                rec["clamped"] = int(
                    sum(np.sum(np.abs(v) >= self._cfg.correction_bound) for v in nxt.values())
                )
                st.correction = {k: v.tolist() for k, v in nxt.items()}
                rec["action"] = "update"
        rec["info"] = dict(outcome.info)
        st.trial += 1
        st.history.append(rec)
        name = f"{STATES}/trial_{st.trial:05d}.json"
        digest = atomic_write_json(self._dir / name, asdict(st))
        append_record(self._dir / MANIFEST, {**rec, "state": name, "sha256": digest})
        if st.consecutive_invalid >= self._cfg.max_consecutive_invalid:
            raise LearningAborted(f"{st.consecutive_invalid} consecutive bad trials (last: {res})")
        return rec

    def run(self) -> LearningState:
        """Run trials until ``config.n_trials`` are complete (continuing a resumed run)."""
        while self.state.trial < self._cfg.n_trials:
            self.step()
        return self.state

    @property
    def solvers(self) -> dict[str, ILCSolver]:
        """Per-axis solvers currently in use (refactored after a revert)."""
        return dict(self._solvers)

    @property
    def corrections(self) -> dict[str, FloatArray]:
        """Correction to be applied in the next trial [rad]."""
        return self.state.correction_arrays()

    @property
    def best_correction(self) -> dict[str, FloatArray]:
        """Correction of the best valid trial so far [rad]."""
        return {k: np.asarray(v, dtype=float) for k, v in self.state.best_correction.items()}
