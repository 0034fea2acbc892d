"""The ``net`` section of the configuration: where the valve board is and how long silence is
tolerated on either end of the link (stack and board read the same values)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class Net(BaseModel):
    """Link to the valve board and motion capture (UDP, protocol v1, docs/protocol.md).

    ``host``/``port`` is the board's address; the simulated board binds to it (loopback by
    default, so nothing listens beyond this machine unless asked to).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    host: str = Field("127.0.0.1", min_length=1, max_length=253, description="board address")
    port: int = Field(47815, ge=1024, le=65535, description="board UDP port")
    heartbeat_timeout_s: float = Field(
        0.15, ge=0.01, le=5.0, description="board vents when no valid setpoint came for this long"
    )
    board_timeout_s: float = Field(
        0.1, ge=0.02, le=5.0, description="stack stops when no board state came for this long"
    )
    rt_priority: int = Field(
        0, ge=0, le=99, description="SCHED_FIFO priority of both loops (0: default scheduling)"
    )
    release_phase_s: float = Field(
        0.001,
        ge=0.0,
        le=0.004,
        description="stack steps released this long after the board's frame of their tick is due",
    )
    reset_timeout_s: float = Field(
        20.0, ge=0.1, le=600.0, description="stack gives up when a reset is not acknowledged"
    )
