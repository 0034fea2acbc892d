"""One clock for the whole stack: integer ticks of the inner loop.

Timing contract (written down once, used everywhere)
----------------------------------------------------
* The inner loop runs at ``inner_rate_hz`` (1 kHz by default, tick period h = 1 ms). Time is
  ``t = k * h`` computed from the integer tick k, never accumulated.
* At inner tick k: (1) the pressure sensors sample the chambers at t = k·h; (2) the three PID
  pressure loops compute the valve commands from the current setpoints; (3) the valve commands are
  held (zero-order hold) over [k·h, (k+1)·h) while the physics integrates.
* The outer loop runs at ``outer_rate_hz`` (50 Hz), an integer divisor ``ratio`` of the inner
  rate (20). Outer step n happens at tick ``ratio * n``: the controller reads the newest
  motion-capture frame *available* at that instant (frames carry their own latency), computes
  pressure setpoints, and these setpoints apply from tick ``ratio * n + command_delay_ticks`` on
  (default delay 0: the setpoints of step n are used for ticks ``ratio*n … ratio*(n+1)-1``).
* Motion capture samples the true state every ``inner_rate_hz / mocap_rate_hz`` ticks; a frame
  captured at tick k becomes available at tick ``k + latency_ticks``.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Clock:
    """Multi-rate clock on integer ticks.

    Parameters
    ----------
    inner_rate_hz : int
        Rate of the pressure loops and of the physics hold [Hz].
    outer_rate_hz : int
        Rate of the angle controller [Hz]; must divide ``inner_rate_hz``.
    """

    inner_rate_hz: int = 1000
    outer_rate_hz: int = 50

    def __post_init__(self) -> None:
        if self.inner_rate_hz <= 0:
            raise ValueError(f"timing.inner_rate_hz must be > 0, got {self.inner_rate_hz}")
        if self.outer_rate_hz <= 0 or self.outer_rate_hz > self.inner_rate_hz:
            raise ValueError(
                f"timing.outer_rate_hz must be in (0, inner_rate_hz={self.inner_rate_hz}], "
                f"got {self.outer_rate_hz}"
            )
        if self.inner_rate_hz % self.outer_rate_hz:
            raise ValueError(
                f"timing.outer_rate_hz={self.outer_rate_hz} must divide "
                f"timing.inner_rate_hz={self.inner_rate_hz} (integer ticks per outer step)"
            )

    @property
    def ratio(self) -> int:
        """Inner ticks per outer step."""
        return self.inner_rate_hz // self.outer_rate_hz

    @property
    def inner_dt(self) -> float:
        """Inner tick period h [s]."""
        return 1.0 / self.inner_rate_hz

    @property
    def outer_dt(self) -> float:
        """Outer step period [s]."""
        return 1.0 / self.outer_rate_hz

    def tick_time(self, tick: int) -> float:
        """Time of inner tick k: t = k / inner_rate [s] (exact, never accumulated)."""
        return tick / self.inner_rate_hz

    def outer_tick(self, step: int) -> int:
        """Inner tick at which outer step n happens: ratio·n."""
        return self.ratio * step

    def outer_time(self, step: int) -> float:
        """Time of outer step n [s]."""
        return self.outer_tick(step) / self.inner_rate_hz

    def steps_for(self, duration_s: float) -> int:
        """Number of outer steps covering ``duration_s`` (rounded to the nearest step)."""
        if duration_s < 0:
            raise ValueError(f"duration_s must be >= 0, got {duration_s}")
        return round(duration_s * self.outer_rate_hz)


def divides(rate_hz: int, base_hz: int, name: str) -> int:
    """Return base/rate, refusing rates that do not divide the base rate.

    Raises
    ------
    ValueError
        Naming ``name`` and the allowed values when ``rate_hz`` does not divide ``base_hz``.
    """
    if rate_hz <= 0 or rate_hz > base_hz or base_hz % rate_hz:
        raise ValueError(
            f"{name}={rate_hz} must be a positive divisor of the inner rate {base_hz} Hz "
            f"(e.g. {', '.join(str(base_hz // d) for d in (2, 4, 5, 10) if base_hz % d == 0)})"
        )
    return base_hz // rate_hz
