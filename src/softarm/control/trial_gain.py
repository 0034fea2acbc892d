r"""Per-trial gain normalisation from the pre-roll hold (``control.trial_gain_max_rel``).

The pressure-to-torque gain of a soft arm drifts from trial to trial (temperature, the bellows'
material, the supply; ±2 % (1σ) on the twin, docs/twin.md). Learning cannot remove it: it is not
repetitive. It is measurable before the move, though. Every task starts with a pre-roll that
holds the start pose under feedback (:func:`softarm.tasks.learning.preroll_samples`), and at a
steady hold the controller's output is

.. math::

    \Delta p_{hold,j} = \frac{k\,\theta_0 - \tau_g(\theta_0)}{\eta_j}
    \quad (\text{per axis}),

so its ratio to the hold of the earlier trials measures the trial's gain relative to theirs:
:math:`\rho_j = \eta_{ref} / \eta_j`, estimated by the projection

.. math::

    \hat\rho_j = \frac{h_j^T \bar h}{\bar h^T \bar h}, \qquad
    \bar h = \frac{1}{j} \sum_{i<j} h_i ,

where :math:`h_i` is the controller output :math:`(\Delta p_\alpha, \Delta p_\beta)` [bar]
averaged over the second half of trial i's pre-roll. From the end of the pre-roll on, the
policy commands

.. math::

    \Delta p_{cmd,k} = \Delta p_k + (\hat\rho_j - 1)\,(\Delta p_k - \Delta p_{sw}),

:math:`\Delta p_{sw}` the output at the switch. The hold itself is already compensated by the
integrator, so only the *change* from it is scaled: the command stays continuous at the switch
and the torque of the move is that of the reference gain, to first order in
:math:`\hat\rho - 1`. The loop gain changes by the same factor, within the certified plant
set's gain corners for the clip used here.

The estimate is used only when it is well determined. The hold must be steady, so the standard
error of :math:`\hat\rho` from the spread of the averaged samples must be at most a quarter of
``max_rel``. The ratio is then clipped to :math:`1 \pm` ``max_rel``. Otherwise
:math:`\hat\rho = 1`, for example at a start pose that needs almost no pressure. The first
trial of a task sets the reference and runs with :math:`\hat\rho = 1`.

Rates: the estimate is formed once per trial, at the first 50 Hz step after the pre-roll.
:class:`TrialGainReference` is the explicit state across the trials of one task. The
pick-and-place pipeline saves the joint learning's reference (:func:`save_reference`,
``joint/gain_reference.json``) and the trials after learning use it
(:func:`load_reference`): the learnt correction was learnt at the learning trials' mean gain, so
the trials are normalised to that gain from their first one; their own holds are not added
(``frozen``), so every trial, and a resumed trials stage, uses the same reference. The joint
learning saves the reference after every completed iteration, and ``softarm learn`` after every
completed trial, beside its snapshot of the arm; a resumed learning continues it
(:func:`kept_reference`, :func:`resume_note`). (Starting the
trials with an empty reference left the first trials of a run at their own drawn gain: on the
twin at seed 2 the return's first four trials were 1.4–1.9° α against 0.8–1.2° after.)
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass
class TrialGainReference:
    """The pre-roll holds of the earlier trials of one task (mutable state across trials).

    Attributes
    ----------
    max_rel : float
        Clip of :math:`|\\hat\\rho - 1|`, in (0, 0.5].
    holds : list of (float, float)
        Each trial's averaged hold :math:`(\\Delta p_\\alpha, \\Delta p_\\beta)` [bar].
    frozen : bool
        Later trials are normalised against ``holds`` but not added to them (the trials after
        learning keep the gain the correction was learnt at).
    """

    max_rel: float
    holds: list[tuple[float, float]] = field(default_factory=list)
    frozen: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_rel) and 0.0 < self.max_rel <= 0.5):
            raise ValueError(f"trial_gain_max_rel must be in (0, 0.5], got {self.max_rel!r}")

    def ratio(self, samples: Array) -> float:
        """:math:`\\hat\\rho` of a trial from its hold samples, shape (n, 2) [bar] (module doc);
        records the trial's hold as a reference for the later ones."""
        s = np.asarray(samples, dtype=float).reshape(-1, 2)
        s = s[np.all(np.isfinite(s), axis=1)]
        if s.shape[0] < 2:
            return 1.0
        h = s.mean(axis=0)
        rho = 1.0
        if self.holds:
            ref = np.mean(np.asarray(self.holds), axis=0)
            nn = float(ref @ ref)
            if nn > 0.0:
                proj = (s @ ref) / nn  # per-sample ratio
                se = float(np.std(proj, ddof=1)) / math.sqrt(proj.size)
                if se <= self.max_rel / 4.0:
                    rho = float(np.clip(h @ ref / nn, 1.0 - self.max_rel, 1.0 + self.max_rel))
        if not self.frozen:
            self.holds.append((float(h[0]), float(h[1])))
        return rho


#: the file name of a saved reference in a learning's directory (``joint/``, a learn run's)
GAIN_REFERENCE = "gain_reference.json"


def reference_for(max_rel: float) -> TrialGainReference | None:
    """A fresh reference for one task's trials with the clip ``max_rel`` (0: normalisation off,
    None)."""
    return TrialGainReference(max_rel) if max_rel > 0 else None


def save_reference(path: Path, ref: TrialGainReference, trials: int | None = None) -> None:
    """Write ``ref``'s holds [bar] to ``path`` (JSON; softarm's own file, replaced whole), with
    ``trials``, the learning trials completed when it was saved (see :func:`resume_note`)."""
    from softarm.results import write_json

    holds = [list(h) for h in ref.holds]
    doc: dict[str, object] = {"max_rel": ref.max_rel, "holds_bar": holds, "unit": "bar"}
    if trials is not None:
        doc["trials"] = int(trials)
    write_json(path, doc)


def resume_note(path: Path, done: int) -> str | None:
    """None when the reference at ``path`` was saved after ``done`` completed trials (the
    learning's durable count at a resume), else a note saying it was not: the reference is
    saved just after the learning's state, so a run killed between the two resumes with the
    reference one trial behind, and its trials are then normalised against that one."""
    try:
        saved = json.loads(path.read_text()).get("trials")
    except (OSError, ValueError, AttributeError):
        return None  # no file yet, or one load_reference reports
    if saved is None or int(saved) == done:
        return None
    return (
        f"{path}: the gain reference was saved after {saved} trials, the learning resumes after "
        f"{done}; its next trials are normalised against the reference as saved"
    )


def kept_reference(path: Path, max_rel: float, *, resume: bool) -> TrialGainReference | None:
    """The reference of one learning's trials: continued from ``path`` when ``resume`` (a fresh
    one otherwise); None when ``max_rel`` is 0. The caller saves it (:func:`save_reference`)
    after every completed trial, with the count, so that a resumed learning normalises its
    trials as the uninterrupted one would (:func:`resume_note` checks the count).

    Raises
    ------
    ValueError
        If ``resume`` and the file is not a saved reference (:func:`load_reference`).
    """
    return load_reference(path, max_rel) if resume else reference_for(max_rel)


def load_reference(
    path: Path, max_rel: float, *, frozen: bool = False
) -> TrialGainReference | None:
    """The reference saved at ``path`` with the clip ``max_rel`` (the current configuration's),
    continued or ``frozen``; a fresh one when the file does not exist; None when ``max_rel`` is
    0.

    Raises
    ------
    ValueError
        If the file is not a saved reference (names the file and the field).
    """
    ref = reference_for(max_rel)
    if ref is None:
        return None
    ref.frozen = frozen
    if not path.is_file():
        return ref
    msg = f"{path}: holds_bar must be a list of [Δp_α, Δp_β], finite numbers in bar"
    try:
        raw = json.loads(path.read_text())["holds_bar"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{msg} ({exc})") from None
    ok = isinstance(raw, list) and all(
        isinstance(h, list)
        and len(h) == 2
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in h)
        for h in raw
    )
    holds = [(float(a), float(b)) for a, b in raw] if ok else []
    if not ok or not all(math.isfinite(v) for h in holds for v in h):
        raise ValueError(msg)
    ref.holds.extend(holds)
    return ref


@dataclass
class TrialGain:
    """One trial's normalisation: collects the hold, then scales the change of the output.

    Parameters
    ----------
    reference : TrialGainReference
        The task's reference (shared by its trials).
    window : (int, int)
        Steps ``[start, stop)`` of the hold average (the second half of the pre-roll); the
        estimate is formed at step ``stop``.
    """

    reference: TrialGainReference
    window: tuple[int, int]
    rho: float = 1.0
    _samples: list[tuple[float, float]] = field(default_factory=list)
    _switch: tuple[float, float] | None = None

    def apply(self, step: int, dp: tuple[float, float]) -> tuple[float, float]:
        """The command's Δp [bar] at ``step`` from the controller's ``dp`` (module doc)."""
        start, stop = self.window
        if step < stop:
            if step >= start:
                self._samples.append((float(dp[0]), float(dp[1])))
            return dp
        if self._switch is None:
            self.rho = self.reference.ratio(np.asarray(self._samples, dtype=float))
            self._switch = (float(dp[0]), float(dp[1]))
        g, sw = self.rho - 1.0, self._switch
        return (dp[0] + g * (dp[0] - sw[0]), dp[1] + g * (dp[1] - sw[1]))
