r"""The identified LPV model of the arm as data (paper eq. (13)).

Per axis :math:`i \in \{\alpha, \beta\}`, from Δp_i [bar] to the angle [rad]:

.. math::

    G_i(s, \bar p, m) = \frac{\eta_i(\bar p)}{T_i(\bar p) s + 1}\,
        \frac{1}{(m + M/4) R_0^2 s^2 + d_i(\bar p) s + k_i(\bar p)},

with each parameter a polynomial in p̄ [bar] in **ascending powers**,
:math:`q(\bar p) = \sum_j c_j \bar p^{\,j}` (coefficient ``c_j`` in [unit of q / bar^j]). Units:
η [N·m/bar], T [s], d [N·m·s/rad], k [N·m/rad]; M link mass [kg], R0 radius [m], m load mass [kg].
The mass enters only through :math:`J = (m + M/4) R_0^2`; gravity [m/s²] is stored for the
feed-forward. An input-to-output *transport delay* τ [s] (pneumatic lines, valve dead time; not
the motion-capture latency, which the identification removes from the data) multiplies the
frequency response, :math:`G_i(s)\,e^{-s\tau}` (:meth:`LPVModel.G`, :meth:`LPVModel.frf`); the
rational realisations (:meth:`LPVModel.to_state_space`, ``to_transfer_function``,
``discretize``) exclude it, and the controller and the learning add it as whole samples. Its
standard deviation ``transport_delay_std_s`` [s] is the identification's uncertainty of τ.
The optional coefficient covariance of each polynomial gives the standard deviation of its
prediction, :math:`\sigma_q(\bar p)^2 = v^\top \Sigma_c v` with
:math:`v = (1, \bar p, \bar p^2, ...)`.

Files: versioned JSON (``"format": "softarm.lpv_model"``, ``"version": 2``; version 2 adds
``transport_delay`` (value and std in s); version-1 files load with τ = 0) with explicit units,
written atomically (temporary file, fsync, rename); :meth:`LPVModel.load` validates every field and
raises :class:`ModelFileError` naming it.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

import control
from softarm import fileload
from softarm.model.discretize import zoh
from softarm.model.errors import ModelFileError
from softarm.model.params import AXES, Axis, AxisParams, inertia

FORMAT = "softarm.lpv_model"
VERSION = 2
SUPPORTED_VERSIONS = (1, 2)
PARAM_UNITS: dict[str, str] = {"eta": "N*m/bar", "T": "s", "d": "N*m*s/rad", "k": "N*m/rad"}
_SCALARS: dict[str, tuple[str, str]] = {
    "link_mass": ("link_mass_kg", "kg"),
    "radius": ("radius_m", "m"),
    "gravity": ("gravity_m_s2", "m/s^2"),
}
_BASIS = "ascending powers of pbar: value = sum_j coeffs[j] * pbar**j"


@dataclass(frozen=True)
class ParamPolynomial:
    """A parameter as a polynomial in p̄ [bar] (ascending powers) with optional coefficient cov."""

    coeffs: tuple[float, ...]
    cov: tuple[tuple[float, ...], ...] | None = None

    def __post_init__(self) -> None:
        if len(self.coeffs) == 0 or not all(math.isfinite(c) for c in self.coeffs):
            raise ValueError(
                f"coeffs must be a non-empty tuple of finite numbers, got {self.coeffs}"
            )
        if self.cov is not None:
            c = np.asarray(self.cov, dtype=float)
            n = len(self.coeffs)
            if c.shape != (n, n) or not np.all(np.isfinite(c)):
                raise ValueError(f"cov must be a finite {n}x{n} matrix, got shape {c.shape}")
            if not np.allclose(c, c.T, rtol=1e-9, atol=0.0):
                raise ValueError("cov must be symmetric")

    @property
    def degree(self) -> int:
        """Polynomial degree."""
        return len(self.coeffs) - 1

    def __call__(self, pbar_bar: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Value at p̄ [bar]."""
        p = np.asarray(pbar_bar, dtype=float)
        return np.asarray(np.polynomial.polynomial.polyval(p, self.coeffs), dtype=float)

    def std(self, pbar_bar: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Prediction standard deviation at p̄ (NaN without covariance)."""
        p = np.asarray(pbar_bar, dtype=float)
        if self.cov is None:
            return np.full(p.shape, np.nan)
        v = np.stack([p**j for j in range(len(self.coeffs))], axis=-1)
        c = np.asarray(self.cov, dtype=float)
        return np.sqrt(np.maximum(np.einsum("...i,ij,...j->...", v, c, v), 0.0))


@dataclass(frozen=True)
class AxisModel:
    """The four parameter polynomials of one axis."""

    eta: ParamPolynomial
    T: ParamPolynomial
    d: ParamPolynomial
    k: ParamPolynomial


@dataclass(frozen=True)
class LPVModel:
    """LPV model in (p̄, m): geometry, range of validity and per-axis parameter polynomials.

    Attributes
    ----------
    link_mass_kg : float
        Link mass M [kg].
    radius_m : float
        Radius R0 [m].
    pbar_range_bar : (float, float)
        Range of p̄ [bar] covered by the identification.
    alpha, beta : AxisModel
        Parameter polynomials per axis.
    gravity_m_s2 : float
        Gravitational acceleration [m/s²].
    transport_delay_s : float
        Input-to-output transport delay τ [s], in [0, 10]; default 0.
    transport_delay_std_s : float
        Standard deviation of τ [s] (≥ 0; 0 when stated by the user or unknown).
    metadata : dict
        Free-form, JSON-serialisable provenance (data files, date, fit report...).
    """

    link_mass_kg: float
    radius_m: float
    pbar_range_bar: tuple[float, float]
    alpha: AxisModel
    beta: AxisModel
    gravity_m_s2: float = 9.81
    metadata: Mapping[str, Any] = field(default_factory=dict)
    transport_delay_s: float = 0.0
    transport_delay_std_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("link_mass_kg", "radius_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not (math.isfinite(self.gravity_m_s2) and self.gravity_m_s2 >= 0):
            raise ValueError(f"gravity_m_s2 must be finite and >= 0, got {self.gravity_m_s2!r}")
        if not (math.isfinite(self.transport_delay_s) and 0.0 <= self.transport_delay_s <= 10.0):
            raise ValueError(
                f"transport_delay_s must be in [0, 10] s, got {self.transport_delay_s!r}"
            )
        if not (math.isfinite(self.transport_delay_std_s) and self.transport_delay_std_s >= 0):
            raise ValueError(
                f"transport_delay_std_s must be finite and >= 0, got {self.transport_delay_std_s!r}"
            )
        lo, hi = self.pbar_range_bar
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(
                f"pbar_range_bar must be finite with lo < hi, got {self.pbar_range_bar}"
            )

    def axis(self, axis: Axis) -> AxisModel:
        """The polynomials of ``axis`` ("alpha" or "beta")."""
        if axis not in AXES:
            raise ValueError(f"axis must be one of {AXES}, got {axis!r}")
        return self.alpha if axis == "alpha" else self.beta

    def _check_pbar(self, pbar_bar: float, extrapolate: bool) -> None:
        lo, hi = self.pbar_range_bar
        if not math.isfinite(pbar_bar):
            raise ValueError(f"pbar_bar must be finite, got {pbar_bar!r}")
        if not extrapolate and not (lo <= pbar_bar <= hi):
            raise ValueError(
                f"pbar_bar = {pbar_bar} is outside the identified range pbar_range_bar = "
                f"[{lo}, {hi}] bar; pass extrapolate=True to evaluate anyway"
            )

    def axis_params(self, axis: Axis, pbar_bar: float, *, extrapolate: bool = False) -> AxisParams:
        """(η, T, d, k) of ``axis`` at p̄ [bar]; ValueError outside the range or if not positive."""
        self._check_pbar(pbar_bar, extrapolate)
        am = self.axis(axis)
        vals = {n: float(getattr(am, n)(pbar_bar)) for n in PARAM_UNITS}
        bad = [n for n, v in vals.items() if not v > 0]
        if bad:
            raise ValueError(
                f"{axis}.{bad[0]} = {vals[bad[0]]} at pbar_bar = {pbar_bar} is not > 0"
            )
        return AxisParams(**vals)

    def param_std(self, axis: Axis, pbar_bar: float, *, extrapolate: bool = False) -> AxisParams:
        """Prediction standard deviations of (η, T, d, k) at p̄ (NaN where no covariance)."""
        self._check_pbar(pbar_bar, extrapolate)
        am = self.axis(axis)
        return AxisParams(**{n: float(getattr(am, n).std(pbar_bar)) for n in PARAM_UNITS})

    def inertia(self, mass_kg: float = 0.0) -> float:
        """:math:`J = (m + M/4) R_0^2` [kg·m²] for load mass ``mass_kg`` ≥ 0."""
        if not (math.isfinite(mass_kg) and mass_kg >= 0):
            raise ValueError(f"mass_kg must be finite and >= 0, got {mass_kg!r}")
        return inertia(mass_kg, self.link_mass_kg, self.radius_m)

    def G(
        self, s: npt.ArrayLike, axis: Axis, pbar_bar: float, mass_kg: float = 0.0, **kw: bool
    ) -> npt.NDArray[np.complex128]:
        """:math:`G_i(s, \\bar p, m)\\,e^{-s\\tau}` at complex ``s`` [rad/s] [rad/bar]."""
        p = self.axis_params(axis, pbar_bar, **kw)
        j = self.inertia(mass_kg)
        ss = np.asarray(s, dtype=complex)
        g = p.eta / ((p.T * ss + 1.0) * (j * ss**2 + p.d * ss + p.k))
        if self.transport_delay_s > 0.0:
            g = g * np.exp(-ss * self.transport_delay_s)
        return np.asarray(g, dtype=complex)

    def frf(
        self, axis: Axis, freq_hz: npt.ArrayLike, pbar_bar: float, mass_kg: float = 0.0, **kw: bool
    ) -> npt.NDArray[np.complex128]:
        """Frequency response :math:`G_i(i 2\\pi f)` at ``freq_hz`` [Hz]."""
        return self.G(2j * np.pi * np.asarray(freq_hz, dtype=float), axis, pbar_bar, mass_kg, **kw)

    def to_transfer_function(
        self, axis: Axis, pbar_bar: float, mass_kg: float = 0.0, **kw: bool
    ) -> control.TransferFunction:
        """``control.TransferFunction`` η / (TJ s³ + (Td + J) s² + (Tk + d) s + k)."""
        p = self.axis_params(axis, pbar_bar, **kw)
        j = self.inertia(mass_kg)
        return control.tf([p.eta], [p.T * j, p.T * p.d + j, p.T * p.k + p.d, p.k])

    def to_state_space(
        self, axis: Axis, pbar_bar: float, mass_kg: float = 0.0, **kw: bool
    ) -> control.StateSpace:
        """Physical realisation, state (θ [rad], θ̇ [rad/s], τ [N·m]), input Δp [bar], output θ."""
        p = self.axis_params(axis, pbar_bar, **kw)
        j = self.inertia(mass_kg)
        a = [[0.0, 1.0, 0.0], [-p.k / j, -p.d / j, 1.0 / j], [0.0, 0.0, -1.0 / p.T]]
        return control.ss(a, [[0.0], [0.0], [p.eta / p.T]], [[1.0, 0.0, 0.0]], [[0.0]])

    def discretize(
        self, axis: Axis, pbar_bar: float, mass_kg: float, dt: float, **kw: bool
    ) -> control.StateSpace:
        """Exact ZOH discretisation of :meth:`to_state_space` at sample time ``dt`` [s]."""
        sys = self.to_state_space(axis, pbar_bar, mass_kg, **kw)
        ad, bd, cd, dd = zoh(sys.A, sys.B, sys.C, sys.D, dt)
        return control.ss(ad, bd, cd, dd, dt)

    # --- files -------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The JSON document (see module docstring)."""
        doc: dict[str, Any] = {"format": FORMAT, "version": VERSION}
        for key, (attr, unit) in _SCALARS.items():
            doc[key] = {"value": float(getattr(self, attr)), "unit": unit}
        doc["pbar_range"] = {"value": [float(v) for v in self.pbar_range_bar], "unit": "bar"}
        doc["transport_delay"] = {
            "value": float(self.transport_delay_s),
            "std": float(self.transport_delay_std_s),
            "unit": "s",
        }
        doc["axes"] = {
            ax: {
                n: {
                    "unit": PARAM_UNITS[n],
                    "variable": "pbar",
                    "variable_unit": "bar",
                    "basis": _BASIS,
                    "coeffs": list(getattr(self.axis(ax), n).coeffs),
                    "coeff_cov": _cov_list(getattr(self.axis(ax), n).cov),
                }
                for n in PARAM_UNITS
            }
            for ax in AXES
        }
        doc["metadata"] = dict(self.metadata)
        return doc

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the model atomically to ``path`` (:func:`softarm.store.atomic_write_bytes`)."""
        try:
            text = json.dumps(self.to_dict(), indent=2, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"metadata is not JSON-serialisable: {exc}") from exc
        from softarm.store import atomic_write_bytes

        atomic_write_bytes(Path(path), (text + "\n").encode("utf-8"))

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> LPVModel:
        """Read and validate a model file; raises :class:`ModelFileError` naming the field.

        The text is read strictly by :func:`softarm.fileload.load_file` (UTF-8 with or without
        BOM, at most 8 MiB, nesting limit, no duplicate keys, no NaN/Infinity), then the model is
        checked by :func:`softarm.model.plausibility.check_model` (an ``ImplausibleModelError``,
        a ``ModelFileError``, for a physically implausible model).
        """
        try:
            doc = fileload.parse_text(fileload.read_text(Path(path)), "json", str(path))
        except fileload.FileLoadError as exc:
            raise ModelFileError(str(exc)) from None
        model = cls.from_dict(doc, source=str(path))
        from softarm.model.plausibility import check_model

        check_model(model, source=str(path))
        return model

    @classmethod
    def from_dict(cls, doc: Any, source: str = "<dict>") -> LPVModel:
        """Validate a JSON document and build the model."""
        return _parse(cls, doc, source)


def _cov_list(cov: tuple[tuple[float, ...], ...] | None) -> list[list[float]] | None:
    return None if cov is None else [list(map(float, row)) for row in cov]


def _fail(source: str, fieldname: str, msg: str) -> ModelFileError:
    return ModelFileError(f"{source}: field '{fieldname}': {msg}")


def _get(obj: Any, key: str, path: str, source: str) -> Any:
    if not isinstance(obj, dict):
        raise _fail(source, path, f"expected an object, got {type(obj).__name__}")
    if key not in obj:
        raise _fail(source, f"{path}.{key}".lstrip("."), "missing")
    return obj[key]


def _number(v: Any, path: str, source: str) -> float:
    try:
        ok = not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(float(v))
    except OverflowError:  # an integer beyond the float range
        ok = False
    if not ok:
        raise _fail(source, path, f"expected a finite number, got {v!r:.40}")
    return float(v)


def _quantity(doc: Any, key: str, unit: str, source: str) -> Any:
    q = _get(doc, key, "", source)
    got = _get(q, "unit", key, source)
    if got != unit:
        raise _fail(source, f"{key}.unit", f"expected {unit!r}, got {got!r}")
    return _get(q, "value", key, source)


def _poly(doc: Any, path: str, name: str, source: str) -> ParamPolynomial:
    unit = _get(doc, "unit", path, source)
    if unit != PARAM_UNITS[name]:
        raise _fail(source, f"{path}.unit", f"expected {PARAM_UNITS[name]!r}, got {unit!r}")
    for key, want in (("variable", "pbar"), ("variable_unit", "bar")):
        got = _get(doc, key, path, source)
        if got != want:
            raise _fail(source, f"{path}.{key}", f"expected {want!r}, got {got!r}")
    raw = _get(doc, "coeffs", path, source)
    if not isinstance(raw, list) or not raw:
        raise _fail(source, f"{path}.coeffs", "expected a non-empty list of numbers")
    coeffs = tuple(_number(c, f"{path}.coeffs[{i}]", source) for i, c in enumerate(raw))
    raw_cov = doc.get("coeff_cov")
    cov = None
    if raw_cov is not None:
        n = len(coeffs)
        if not isinstance(raw_cov, list) or len(raw_cov) != n:
            raise _fail(source, f"{path}.coeff_cov", f"expected a {n}x{n} list of lists or null")
        rows = []
        for i, row in enumerate(raw_cov):
            if not isinstance(row, list) or len(row) != n:
                raise _fail(source, f"{path}.coeff_cov[{i}]", f"expected a list of {n} numbers")
            rows.append(
                tuple(_number(v, f"{path}.coeff_cov[{i}][{j}]", source) for j, v in enumerate(row))
            )
        cov = tuple(rows)
    try:
        return ParamPolynomial(coeffs, cov)
    except ValueError as exc:
        raise _fail(source, path, str(exc)) from exc


def _parse(cls: type[LPVModel], doc: Any, source: str) -> LPVModel:
    fmt = _get(doc, "format", "", source)
    if fmt != FORMAT:
        raise _fail(source, "format", f"expected {FORMAT!r}, got {fmt!r}")
    version = _get(doc, "version", "", source)
    if isinstance(version, bool) or version not in SUPPORTED_VERSIONS:
        raise _fail(
            source, "version", f"unsupported version {version!r} (supported: {SUPPORTED_VERSIONS})"
        )
    known = {"format", "version", "pbar_range", "axes", "metadata", *_SCALARS}
    if version >= 2:
        known.add("transport_delay")
    extra = sorted(set(doc) - known)
    if extra:
        raise _fail(source, extra[0], "unknown field")
    kwargs: dict[str, Any] = {}
    for key, (attr, unit) in _SCALARS.items():
        kwargs[attr] = _number(_quantity(doc, key, unit, source), f"{key}.value", source)
    rng = _quantity(doc, "pbar_range", "bar", source)
    if not isinstance(rng, list) or len(rng) != 2:
        raise _fail(source, "pbar_range.value", f"expected [lo, hi], got {rng!r}")
    kwargs["pbar_range_bar"] = tuple(
        _number(v, f"pbar_range.value[{i}]", source) for i, v in enumerate(rng)
    )
    axes = _get(doc, "axes", "", source)
    for ax in AXES:
        a = _get(axes, ax, "axes", source)
        kwargs[ax] = AxisModel(
            **{
                n: _poly(_get(a, n, f"axes.{ax}", source), f"axes.{ax}.{n}", n, source)
                for n in PARAM_UNITS
            }
        )
    if version >= 2:
        tau = _quantity(doc, "transport_delay", "s", source)
        kwargs["transport_delay_s"] = _number(tau, "transport_delay.value", source)
        std = _get(doc["transport_delay"], "std", "transport_delay", source)
        kwargs["transport_delay_std_s"] = _number(std, "transport_delay.std", source)
    meta = doc.get("metadata", {})
    if not isinstance(meta, dict):
        raise _fail(source, "metadata", "expected an object")
    kwargs["metadata"] = meta
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise ModelFileError(f"{source}: {exc}") from exc
