"""The end of a command's cell on every exit path (normal end, protective stop, failed run,
error, Ctrl-C): :func:`softarm.cli_guard.guarded` closes every cell
:func:`softarm.cli_run.open_cell` opened (:mod:`softarm.backends.lifecycle`), so the capture
thread of ``--backend mocap`` ends, its client is released and every link session's socket is
closed; the capture counts reach ``metrics.json`` and the command's output."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from softarm.backends.base import Command, Measurement
from softarm.backends.lifecycle import close_cells, open_cells
from softarm.cli_guard import guarded
from softarm.cli_run import open_cell
from softarm.pipeline.errors import RunFailedError
from softarm.runner import run
from softarm.supervisor import Supervisor, SupervisorConfig
from tests.net_support import HOLD_BAR, Hold, served_board
from tests.test_track_cli import _model

#: paced by the wall clock: `make test` runs these alone, before the rest in parallel
pytestmark = pytest.mark.realtime

FAKE = "tests.mocap_fake:fake_cell"


class Raising(Hold):
    """Holds, then raises ``exc`` at step ``at``."""

    def __init__(self, exc: BaseException, at: int = 10) -> None:
        super().__init__()
        self.exc, self.at = exc, at

    def command(self, step: int, time_s: float, meas: Measurement) -> tuple[Command, Any]:
        if step == self.at:
            raise self.exc
        return super().command(step, time_s, meas)


def _mocap_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == "mocap" and t.is_alive()]


def _body(cfg: Any, options: list[str], policy: Any, steps: int, seen: list[Any]) -> Any:
    """A command body: open the cell as a command does, one supervised hold, then fail the run
    if it stopped (as the pipeline does on a stop it cannot go on from)."""

    def go() -> None:
        cell = open_cell(FAKE, options, cfg, 0)
        seen.append(cell)
        sup = Supervisor(SupervisorConfig(max_pressure_bar=cfg.safety.max_pressure_bar))
        log = run(cell.backend(), policy, steps, HOLD_BAR, 0.2, supervisor=sup)
        if log.stopped:
            raise RunFailedError(f"protective stop: {sup.stop_reason}")

    return go


def _assert_closed(cell: Any, board: Any) -> None:
    assert not cell.source.alive and cell.source.mc is None  # thread ended, client released
    assert cell.backends and all(b.sock.fileno() == -1 for b in cell.backends)
    assert cell not in open_cells()
    time.sleep(0.1)  # the board's thread takes the last setpoints
    assert np.all(board._sp == 0.0)  # vented


@pytest.mark.parametrize(
    ("case", "options", "policy", "outcome"),
    [
        ("normal end", [], Hold(), None),
        ("protective stop", ["frozen_after_s=0.5"], Hold(), 3),
        ("error", [], Raising(RuntimeError("a bug")), RuntimeError),
        ("Ctrl-C", [], Raising(KeyboardInterrupt()), 130),
    ],
)
def test_every_exit_path_closes_the_mocap_cell(
    case: str, options: list[str], policy: Any, outcome: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    before = len(_mocap_threads())
    seen: list[Any] = []
    with served_board() as s:
        opts = [*options, f"port={s.cfg.net.port}"]
        go = _body(s.cfg, opts, policy, 50, seen)
        if outcome is None:
            guarded(go)
        elif isinstance(outcome, int):
            with pytest.raises(typer.Exit) as exit_info:
                guarded(go)
            assert exit_info.value.exit_code == outcome
        else:
            with pytest.raises(outcome):
                guarded(go)
        (cell,) = seen
        _assert_closed(cell, s.board)
    assert len(_mocap_threads()) == before, case
    err = capsys.readouterr().err
    assert f"mocap: {cell.source.frames} frames" in err and "capture thread stopped" in err


def test_a_client_blocked_on_a_silent_server_is_reported_and_the_rest_closed(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """A client whose server went silent blocks inside the library and cannot be interrupted:
    closing waits its time-out (1 s), vents and closes the link sessions all the same, and the
    command's line says the capture thread is still blocked."""
    seen: list[Any] = []
    with served_board() as s:
        go = _body(s.cfg, ["silent_after_s=0.5", f"port={s.cfg.net.port}"], Hold(), 50, seen)
        with pytest.raises(typer.Exit) as exit_info:
            guarded(go)
        assert exit_info.value.exit_code == 3  # the protective stop on the silent stream
        (cell,) = seen
        assert cell.source.alive and cell.source.mc is None  # released when its call returns
        assert all(b.sock.fileno() == -1 for b in cell.backends)
    assert "capture thread still blocked in the library" in capsys.readouterr().err
    cell.fake.wake.set()  # the server speaks again: the call returns and the thread ends
    cell.source._thread.join(1.0)
    assert not cell.source.alive


def test_net_and_user_backend_cells_close_their_backends() -> None:
    """The same close hook for ``--backend net`` (every session's socket) and a user backend
    wrapped by :class:`~softarm.backends.registry.BackendCell` (its ``close()`` called)."""
    from softarm.backends.registry import make_cell
    from softarm.simconfig import load_config

    with served_board() as s:
        net = make_cell("net", s.cfg, 0, {"port": s.cfg.net.port})
        sessions = [net.backend(), net.backend()]
        net.close()
        net.close()  # idempotent
    assert all(b.sock.fileno() == -1 for b in sessions)
    user = make_cell("examples/linear_arm_backend.py:LinearArm", load_config(), 0, {})
    backend = user.backend()
    calls: list[int] = []
    backend.close = lambda: calls.append(1)  # type: ignore[method-assign]
    user.close()
    assert calls == [1]


def test_a_cell_that_fails_to_close_is_reported_not_raised() -> None:
    class Broken:
        kind = "broken"

        def close(self) -> None:
            raise OSError("port gone")

    from softarm.backends.lifecycle import opened

    before = {id(c) for c in open_cells()}
    opened(Broken())
    lines = close_cells(before)
    assert lines == ["broken: closing failed: OSError: port gone"]
    assert not [c for c in open_cells() if id(c) not in before]


def test_track_writes_the_capture_counts_to_metrics_and_its_output(tmp_path: Path) -> None:
    """``softarm track`` on the capture backend: ``metrics.json`` carries the capture counts
    under ``realtime.capture`` (the numbers the source counted), the output their line, and the
    command leaves no capture thread behind."""
    from softarm.cli import app

    before = len(_mocap_threads())
    with served_board() as s:
        args = ["track", "--backend", FAKE, "--backend-option", f"port={s.cfg.net.port}"]
        args += ["--model", str(_model(tmp_path / "m.json")), "--load-only"]
        args += ["--no-closed-loop-sine", "--out", str(tmp_path / "run")]
        res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    cap = metrics["realtime"]["capture"]
    assert cap["frames"] > 100 and cap["repeated"] == 0 and cap["occluded"] == 0
    assert cap["library_errors"] == 0 and 0 < cap["max_interval_s"] < 1.0
    line = next(ln for ln in res.output.splitlines() if ln.startswith("mocap: "))
    assert int(line.split()[1]) >= cap["frames"]  # counted on until the cell closed
    assert line.endswith("capture thread stopped"), line
    assert len(_mocap_threads()) == before
