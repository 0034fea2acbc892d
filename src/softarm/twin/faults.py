"""Fault injection for the simulated backend (never available on hardware).

Faults are configured under ``twin.faults`` (a list), so only the simulated arm can read them: a
hardware backend has no twin section. Each fault acts in a time window [start_s, start_s +
duration_s) of every trial (times from the trial's tick 0), deterministically; random dropouts
draw from the trial's seeded generator. The faults of :data:`WHOLE_TRIAL_KINDS` (a leak, a
heavier object, a displaced object) change the arm or the scene itself and act for the whole
trial, from the reset on; a window for them is refused.

=================  =========================================================  ====================
kind               effect                                                     ``value``
=================  =========================================================  ====================
mocap_dropout      frames missing (valid False, NaN); with ``probability``    —
                   set, each 50 Hz measurement drops with that probability
mocap_freeze       the frame number and angles stop updating (stale)          —
mocap_nan          angles NaN while the frame is flagged valid (bad driver)   —
mocap_flip         α jumps by 180° (marker swap)                              —
mocap_bias         α offset                                                   degrees
mocap_latency      frames delivered ``value`` outer steps late                steps
pressure_nan       pressure sensor ``channel`` reads NaN                      —
valve_saturation   spool command of ``channel`` stuck at ``value``            in [-1, 1]
leak               chamber ``channel`` leaks to ambient                       C [dm³/(s·bar)]
setpoint_scale     setpoints multiplied (a wrong gain upstream)               factor
heavier_object     object (and mounted load) heavier                          factor
missed_pick        object displaced sideways on the tray                      mm
=================  =========================================================  ====================
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

from softarm.backends.base import Measurement
from softarm.twin import pidx as P

FaultKind = Literal[
    "mocap_dropout",
    "mocap_freeze",
    "mocap_nan",
    "mocap_flip",
    "mocap_bias",
    "mocap_latency",
    "pressure_nan",
    "valve_saturation",
    "leak",
    "setpoint_scale",
    "heavier_object",
    "missed_pick",
]
MOCAP_KINDS = {"mocap_dropout", "mocap_freeze", "mocap_nan", "mocap_flip", "mocap_bias"}
WHOLE_TRIAL_KINDS = {"leak", "heavier_object", "missed_pick"}
"""Kinds packed into the arm's parameters at the reset: they have no time window."""


class FaultSpec(BaseModel):
    """One injected fault (see the module table)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    kind: FaultKind
    start_s: float = Field(0.0, ge=0, le=1e5)
    duration_s: float = Field(1e9, gt=0, le=1e9)
    channel: int = Field(0, ge=0, le=2, description="bellows A, B, C = 0, 1, 2")
    value: float = Field(0.0, ge=-1e3, le=1e3)
    probability: float = Field(0.0, ge=0, le=1)

    @model_validator(mode="after")
    def _check(self) -> FaultSpec:
        if self.kind == "valve_saturation" and not -1.0 <= self.value <= 1.0:
            raise ValueError("twin.faults: valve_saturation value must be in [-1, 1]")
        if self.kind in ("setpoint_scale", "heavier_object") and self.value <= 0:
            raise ValueError(f"twin.faults: {self.kind} value (a factor) must be > 0")
        if self.kind == "leak" and self.value <= 0:
            raise ValueError("twin.faults: leak value (conductance) must be > 0")
        if self.kind in WHOLE_TRIAL_KINDS and (self.start_s != 0.0 or self.duration_s != 1e9):
            raise ValueError(
                f"twin.faults: {self.kind} acts for the whole trial; start_s and duration_s "
                "cannot be set for it"
            )
        if self.kind == "mocap_latency" and (self.value < 1 or self.value != int(self.value)):
            raise ValueError(
                "twin.faults: mocap_latency value must be a whole number of steps >= 1"
            )
        return self

    def window_ticks(self, rate_hz: int) -> tuple[int, int]:
        """The window as inner ticks [t0, t1) (rounded once, so no float edge effects)."""
        t0 = round(self.start_s * rate_hz)
        t1 = round(min(self.start_s + self.duration_s, 1e12) * rate_hz)
        return t0, t1

    def active(self, tick: int, rate_hz: int) -> bool:
        """Whether the fault acts at inner tick ``tick`` of the trial."""
        t0, t1 = self.window_ticks(rate_hz)
        return t0 <= tick < t1


class FaultInjector:
    """Applies the configured faults around one simulated arm."""

    def __init__(self, faults: tuple[FaultSpec, ...], inner_rate_hz: int) -> None:
        self.faults = faults
        self.rate = inner_rate_hz
        self._last: Measurement | None = None
        self._delay: deque[Measurement] = deque()
        self.injected: dict[str, int] = {}

    def _count(self, kind: str) -> None:
        self.injected[kind] = self.injected.get(kind, 0) + 1

    def pack(self, p: NDArray[np.float64], radius_m: float) -> NDArray[np.float64]:
        """Kernel-level faults into the packed parameters (called at each reset)."""
        v = p.copy()
        for f in self.faults:
            t0, t1 = f.window_ticks(self.rate)
            if f.kind == "pressure_nan":
                v[P.PNAN_CH], v[P.PNAN_T0], v[P.PNAN_T1] = f.channel, t0, t1
            elif f.kind == "valve_saturation":
                v[P.SAT_CH], v[P.SAT_U], v[P.SAT_T0], v[P.SAT_T1] = f.channel, f.value, t0, t1
            elif f.kind == "leak":
                v[P.LEAK_CH], v[P.LEAK_C] = f.channel, f.value * 1e-8
            elif f.kind == "heavier_object":
                v[P.OBJ_MASS] *= f.value
            elif f.kind == "missed_pick":
                v[P.OBJ_A] += f.value * 1e-3 / radius_m
        self._last = None
        self._delay.clear()
        return v

    def load_factor(self) -> float:
        """Factor on a mounted load (heavier_object)."""
        out = 1.0
        for f in self.faults:
            if f.kind == "heavier_object":
                out *= f.value
        return out

    def setpoints(self, sp: NDArray[np.float64], tick: int) -> NDArray[np.float64]:
        """Setpoints as the faulty upstream would send them at outer tick ``tick``."""
        for f in self.faults:
            if f.kind == "setpoint_scale" and f.active(tick, self.rate):
                sp = sp * f.value
                self._count(f.kind)
        return sp

    def measurement(self, m: Measurement, rng: np.random.Generator) -> Measurement:
        """Motion-capture faults applied to a fresh measurement."""
        t = m.tick
        out = m
        for f in self.faults:
            if f.kind == "mocap_latency" and f.active(t, self.rate):
                self._delay.append(out)
                while len(self._delay) > int(f.value) + 1:
                    self._delay.popleft()
                out = _with_frame_of(out, self._delay[0])
                self._count(f.kind)
        for f in self.faults:
            if f.kind not in MOCAP_KINDS:
                continue
            on = f.active(t, self.rate)
            if f.kind == "mocap_dropout" and f.probability > 0:
                on = on and rng.random() < f.probability
            if not on:
                continue
            self._count(f.kind)
            if f.kind == "mocap_dropout":
                out = replace(
                    out, alpha_rad=math.nan, beta_rad=math.nan, valid=False, radius_m=math.nan
                )
            elif f.kind == "mocap_freeze" and self._last is not None:
                out = _with_frame_of(out, self._last)
            elif f.kind == "mocap_nan":
                out = replace(out, alpha_rad=math.nan, beta_rad=math.nan, radius_m=math.nan)
            elif f.kind == "mocap_flip":
                a = (out.alpha_rad + 2 * math.pi) % (2 * math.pi) - math.pi
                out = replace(out, alpha_rad=a)
            elif f.kind == "mocap_bias":
                out = replace(out, alpha_rad=out.alpha_rad + math.radians(f.value))
        self._last = out
        return out


def _with_frame_of(m: Measurement, frame: Measurement) -> Measurement:
    """``m`` with the motion-capture frame (number, capture time, angles, radius, validity) of
    ``frame``; the pressures and the rest stay those of ``m``."""
    return replace(
        m,
        frame=frame.frame,
        capture_time_s=frame.capture_time_s,
        alpha_rad=frame.alpha_rad,
        beta_rad=frame.beta_rad,
        valid=frame.valid,
        radius_m=frame.radius_m,
    )
