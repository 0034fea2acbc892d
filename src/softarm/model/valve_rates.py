r"""The valves' rate limits as data: how fast each bellows pressure can rise and fall.

A proportional valve fully open to the supply (filling) or to the exhaust (venting) moves the
bellows pressure at a rate set by its flow capacity. In the ISO 6358 form the mass flow is
:math:`C \rho_0 p_{up} \varphi(p_{dn}/p_{up})`, so for a chamber of volume V (isothermal venting)

.. math::

    \dot p_{vent}(p) \approx \frac{R T}{V} C \rho_0 (p + p_{atm})\,
        \varphi\!\left(\frac{p_{atm}}{p + p_{atm}}\right), \qquad
    \dot p_{fill}(p) \approx \frac{k R T}{V} C \rho_0 p_s\,
        \varphi\!\left(\frac{p + p_{atm}}{p_s}\right):

venting is choked (:math:`\varphi = 1`) and proportional to the *absolute* pressure as long as
:math:`p_{atm}/(p+p_{atm}) \le b`, and slows down near the ambient; filling is nearly constant
while choked and slows down towards the supply. Both change with the pressure level p [bar
gauge], so the limits are stored as functions of it: per bellows and direction a straight line
:math:`r(p) = r_0 + r_1 (p - p_{ref})` [bar/s] fitted to the measured rates
(:mod:`softarm.sysid.valve_rates`), valid over the measured levels ``levels_bar`` and
extrapolated linearly beyond them (the choked law), never below ``floor_fraction`` of its value
at the nearest measured level.

:meth:`ValveRates.stated` is the user's statement (``learning.valve_fill_rate_bar_s``,
``learning.valve_rate_bar_s``): constant in p, the prior and fallback of the identification.
Units: bar (gauge) and bar/s, as everywhere at the edges of the stack.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
DIRECTIONS = ("fill", "vent")
BELLOWS = ("A", "B", "C")


@dataclass(frozen=True)
class RateLine:
    r"""One rate limit :math:`r(p) = r_0 + r_1 (p - p_{ref})` [bar/s] over ``levels_bar``.

    Attributes
    ----------
    r0_bar_s : float
        Rate at ``p_ref_bar`` [bar/s] (> 0).
    r1_per_s : float
        Slope [bar/s per bar = 1/s].
    p_ref_bar : float
        Reference level [bar gauge].
    levels_bar : (float, float)
        Measured range of levels [bar gauge] (the fit's support).
    source : str
        ``"identified"`` or ``"stated"`` (the prior, used where the data did not suffice).
    samples : int
        Number of fully-open samples the line was fitted to (0 for the stated one).
    residual_std_bar_s : float
        Standard deviation of the fit's residuals [bar/s].
    """

    r0_bar_s: float
    r1_per_s: float = 0.0
    p_ref_bar: float = 0.0
    levels_bar: tuple[float, float] = (-np.inf, np.inf)
    source: str = "stated"
    samples: int = 0
    residual_std_bar_s: float = 0.0
    floor_fraction: float = 0.5

    def __post_init__(self) -> None:
        if not (np.isfinite(self.r0_bar_s) and self.r0_bar_s > 0):
            raise ValueError(f"r0_bar_s must be a finite rate > 0 bar/s, got {self.r0_bar_s!r}")

    def __call__(self, p_bar: npt.ArrayLike) -> FloatArray:
        """Rate limit [bar/s] at the levels ``p_bar`` [bar gauge]."""
        p = np.asarray(p_bar, dtype=float)
        lo, hi = self.levels_bar
        r = self.r0_bar_s + self.r1_per_s * (p - self.p_ref_bar)
        edge = self.r0_bar_s + self.r1_per_s * (np.clip(p, lo, hi) - self.p_ref_bar)
        return np.asarray(np.maximum(r, self.floor_fraction * edge), dtype=float)

    def record(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {
            "r0_bar_s": self.r0_bar_s,
            "r1_per_s": self.r1_per_s,
            "p_ref_bar": self.p_ref_bar,
            "levels_bar": [float(v) if np.isfinite(v) else None for v in self.levels_bar],
            "source": self.source,
            "samples": self.samples,
            "residual_std_bar_s": self.residual_std_bar_s,
            "floor_fraction": self.floor_fraction,
        }

    @classmethod
    def from_record(cls, rec: dict[str, Any]) -> RateLine:
        """Inverse of :meth:`record`."""
        return cls(
            float(rec["r0_bar_s"]),
            float(rec["r1_per_s"]),
            float(rec["p_ref_bar"]),
            (_level(rec["levels_bar"][0], -np.inf), _level(rec["levels_bar"][1], np.inf)),
            str(rec["source"]),
            int(rec["samples"]),
            float(rec["residual_std_bar_s"]),
            float(rec.get("floor_fraction", 0.5)),
        )


def _level(v: Any, default: float) -> float:
    """A stored level [bar]; None (unbounded) → ``default``."""
    return default if v is None else float(v)


@dataclass(frozen=True)
class ValveRates:
    """Fill and vent rate limits of bellows A, B, C as functions of their pressure level.

    Attributes
    ----------
    fill, vent : tuple of RateLine
        One line per bellows (A, B, C).
    metadata : dict
        Where the figures come from (experiment, sample rate, prior).
    """

    fill: tuple[RateLine, RateLine, RateLine]
    vent: tuple[RateLine, RateLine, RateLine]
    metadata: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def stated(cls, fill_bar_s: float, vent_bar_s: float) -> ValveRates:
        """The user's constant statement (prior / fallback)."""
        f, v = RateLine(float(fill_bar_s)), RateLine(float(vent_bar_s))
        return cls((f, f, f), (v, v, v), {"source": "stated"})

    def rates(self, direction: str, p_bar: npt.ArrayLike) -> FloatArray:
        """Rate limits [bar/s] of ``direction`` at levels ``p_bar`` of shape (3, …) (A, B, C)."""
        lines = self.lines(direction)
        p = np.asarray(p_bar, dtype=float)
        if p.shape[:1] != (3,):
            raise ValueError(f"p_bar must have the three bellows first, got shape {p.shape}")
        return np.stack([lines[i](p[i]) for i in range(3)])

    def min_rate(self, direction: str, lo_bar: float, hi_bar: float) -> float:
        """Smallest rate limit [bar/s] of ``direction`` over the levels [lo, hi] (any bellows)."""
        ends = np.array([lo_bar, hi_bar], dtype=float)
        return float(min(np.min(line(ends)) for line in self.lines(direction)))

    @property
    def identified(self) -> bool:
        """Whether any line comes from measurement."""
        return any(line.source == "identified" for line in (*self.fill, *self.vent))

    def lines(self, direction: str) -> tuple[RateLine, RateLine, RateLine]:
        if direction not in DIRECTIONS:
            raise ValueError(f"direction must be one of {DIRECTIONS}, got {direction!r}")
        return self.fill if direction == "fill" else self.vent

    def record(self) -> dict[str, Any]:
        """JSON-ready form (``valve_rates.json``)."""
        return {
            "format": "softarm.valve_rates/1",
            "fill": {b: line.record() for b, line in zip(BELLOWS, self.fill, strict=True)},
            "vent": {b: line.record() for b, line in zip(BELLOWS, self.vent, strict=True)},
            "metadata": self.metadata,
        }

    def save(self, path: Path) -> None:
        """Write :meth:`record` atomically."""
        from softarm.store import atomic_write_bytes

        text = json.dumps(self.record(), indent=1) + "\n"
        atomic_write_bytes(Path(path), text.encode("utf-8"))

    @classmethod
    def load(cls, path: Path) -> ValveRates:
        """Read a ``valve_rates.json``; ValueError naming the field on a malformed file."""
        try:
            rec = json.loads(Path(path).read_text(encoding="utf-8"))
            if not isinstance(rec, dict) or rec.get("format") != "softarm.valve_rates/1":
                raise ValueError("field 'format' must be 'softarm.valve_rates/1'")
            lines = {d: tuple(RateLine.from_record(rec[d][b]) for b in BELLOWS) for d in DIRECTIONS}
        except (OSError, KeyError, TypeError, ValueError) as exc:  # JSONDecodeError included
            raise ValueError(f"{path}: not a valve-rates file ({exc})") from None
        return cls(lines["fill"], lines["vent"], dict(rec.get("metadata", {})))  # type: ignore[arg-type]
