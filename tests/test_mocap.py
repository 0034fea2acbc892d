"""The motion-capture adapter: a rigid body's pose → (α, β, R) against known poses and the
forward map (several calibrations and orientations), invalid and occluded bodies, and the live
path: a :class:`MocapNetBackend` on a virtual board

* through the real library's VRPN network client against a VRPN tracker server simulated in
  this process (``tests/vrpn_peer.py``), streaming a known trajectory,
* with the real library's own ``mock`` system type (its types and GIL-releasing
  ``waitForNextFrame``, serving a fixed pose), and
* with a fake that has libmotioncapture's exact Python API (``connect(type, cfg)`` → an object
  with ``waitForNextFrame()`` and ``rigidBodies``: name → ``RigidBody(name, position,
  rotation)``, ``rotation`` with ``w, x, y, z``), for moving poses, occlusion and silence.

The library's Vicon, OptiTrack and Qualisys clients need their vendors' servers, which no test
here runs.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest

from softarm.backends.mocap import MocapSource, mocap_cell
from softarm.backends.mocap_pose import BaseFrame, link_rotation, matrix_quat, pose_of, spherical_of
from softarm.runner import run
from softarm.supervisor import Supervisor, SupervisorConfig
from tests.mocap_fake import R0, FakeMotionCapture, moving
from tests.net_support import HOLD_BAR, Hold, served_board, stop_time

#: paced by the wall clock: `make test` runs these alone, before the rest in parallel
pytestmark = pytest.mark.realtime

# float32 poses (the library reports Eigen floats): ~6e-8 relative, so 1e-6 rad / 1e-6 m
F32_TOL = 1e-6


def _rot(rng: np.random.Generator) -> tuple[float, float, float, float]:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def _bases() -> list[BaseFrame]:
    rng = np.random.default_rng(7)
    z_up = matrix_quat(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]).T)
    return [
        BaseFrame(),
        BaseFrame(centre_m=(1.2, -0.4, 0.9), axes_quat=z_up),  # capture z up = arm e_x
        BaseFrame(
            centre_m=(0.3, 2.0, 1.1),
            axes_quat=_rot(rng),
            body_quat=_rot(rng),
            tip_offset_m=(0.01, -0.02, 0.03),
        ),
        BaseFrame(centre_m=(-2, 0, 0.5), axes_quat=_rot(rng), body_quat=_rot(rng)),
    ]


@pytest.mark.parametrize("base", _bases(), ids=["identity", "z-up", "general", "rotated"])
def test_round_trip_with_the_forward_map(base: BaseFrame) -> None:
    rng = np.random.default_rng(1)
    for _ in range(200):
        a, b = rng.uniform(-math.radians(75), math.radians(75), 2)
        r = R0 + rng.uniform(-0.01, 0.01)
        p, q = pose_of(a, b, r, base)
        s = spherical_of(p, q, base, R0)
        assert s.ok, s
        assert abs(s.alpha_rad - a) < 1e-9 and abs(s.beta_rad - b) < 1e-9
        assert abs(s.radius_m - r) < 1e-9
        s32 = spherical_of(np.float32(p), np.float32(q), base, R0)  # what the library hands out
        assert abs(s32.alpha_rad - a) < F32_TOL and abs(s32.beta_rad - b) < F32_TOL
        assert abs(s32.radius_m - r) < F32_TOL


def test_the_angles_mean_what_the_twin_means() -> None:
    """The tip position of the forward map is the twin's ``tip_position`` (R n with
    n = (sin β, −cos β sin α, cos β cos α), e_x up)."""
    from softarm.twin.core import tip_position

    rng = np.random.default_rng(2)
    out = np.zeros(3)
    for _ in range(50):
        a, b = rng.uniform(-1.2, 1.2, 2)
        tip_position(a, b, R0, out)
        p, _ = pose_of(a, b, R0, BaseFrame())
        np.testing.assert_allclose(p, out, atol=1e-12)
        np.testing.assert_allclose(link_rotation(a, b)[:, 2] * R0, out, atol=1e-12)


def test_known_poses() -> None:
    """Identity calibration: at rest the tip is R0 along e_z; +α turns it towards −e_y, +β up
    (+e_x, against gravity)."""
    base = BaseFrame()
    s = spherical_of((0, 0, R0), (1, 0, 0, 0), base, R0)
    assert s.ok and s.alpha_rad == 0 and s.beta_rad == 0 and s.radius_m == pytest.approx(R0)
    a = math.radians(30)  # rotation by α about e_x: q = (cos α/2, sin α/2, 0, 0)
    tip = (0.0, -R0 * math.sin(a), R0 * math.cos(a))
    s = spherical_of(tip, (math.cos(a / 2), math.sin(a / 2), 0, 0), base, R0)
    assert s.ok and s.alpha_rad == pytest.approx(a) and abs(s.beta_rad) < 1e-12
    b = math.radians(20)  # β about e_y: q = (cos β/2, 0, sin β/2, 0)
    tip = (R0 * math.sin(b), 0.0, R0 * math.cos(b))
    s = spherical_of(tip, (math.cos(b / 2), 0, math.sin(b / 2), 0), base, R0)
    assert s.ok and s.beta_rad == pytest.approx(b) and abs(s.alpha_rad) < 1e-12


def test_invalid_poses_are_invalid() -> None:
    base = BaseFrame()
    p, q = pose_of(0.3, -0.2, R0, base)
    assert spherical_of(p, q, base, R0).ok
    bad = {
        "nan position": ((math.nan, 0, 0), q),
        "zero quaternion (occluded)": (p, (0, 0, 0, 0)),
        "nan quaternion": (p, (math.nan, 0, 0, 0)),
        "non-unit quaternion": (p, tuple(2 * np.asarray(q))),
        "radius far from R0": (tuple(np.asarray(p) * 1.5), q),
        "orientation disagrees": (p, pose_of(0.3 + math.radians(20), -0.2, R0, base)[1]),
        "wrong shape": ((0, 0), q),
    }
    for name, (pp, qq) in bad.items():
        s = spherical_of(pp, qq, base, R0)
        assert not s.ok and s.why, name


def test_source_counts_frames_and_marks_occluded_bodies_invalid() -> None:
    base = _bases()[2]
    speed = 0.5  # rad/s in α: every frame's pose differs

    def angles(t: float) -> tuple[float, float]:
        return 0.2 + speed * t, -0.1

    mc = FakeMotionCapture(base, angles, rate_hz=1000, occluded=lambda t: t > 0.01)
    src = MocapSource(mc, "arm", base, R0)
    first = [src.poll() for _ in range(10)]
    assert all(s is not None and s.pose.ok for s in first)
    assert [s.frame for s in first if s is not None] == list(range(1, 11))
    last = first[-1]
    assert last is not None
    assert last.pose.alpha_rad == pytest.approx(0.2 + speed * 0.01, abs=F32_TOL)
    assert last.pose.radius_m == pytest.approx(R0, abs=F32_TOL)
    hidden = src.poll()
    assert hidden is not None and not hidden.pose.ok and hidden.frame == 11
    assert src.counter.counts["occluded"] == 1 and "implausible" not in src.counter.counts
    other = MocapSource(mc, "no such body", base, R0)
    assert not other.poll().pose.ok and other.counts()["occluded"] == 1
    mc._bodies = {}
    mc.waitForNextFrame = lambda: None  # a frame without any body (VRPN between updates)
    assert src.poll() is None and src.counts()["empty"] == 1 and src.latest is hidden
    c = src.counts()
    assert (c["frames"], c["occluded"], c["repeated"], c["library_errors"]) == (11, 1, 0, 0)


def test_a_repeated_pose_is_no_new_frame_and_an_implausible_one_is_counted() -> None:
    """A pose bit-identical to the previous one (a stalled tracker) leaves the frame number
    and the receive time where they were and is counted ``repeated``; a pose whose radius is
    far from R0 is a numbered, invalid, ``implausible`` frame."""
    base = BaseFrame()
    clock = iter(np.arange(0.0, 10.0, 0.005))  # a frame every 5 ms
    mc = FakeMotionCapture(base, moving)
    mc.waitForNextFrame = lambda: None
    src = MocapSource(mc, "arm", base, R0, now=lambda: float(next(clock)))
    p, q = pose_of(0.1, 0.2, R0, base)
    mc._bodies = {"arm": _body(p, q)}
    first = src.poll()
    assert first is not None and first.frame == 1
    for _ in range(5):
        assert src.poll() is None  # the same pose, bit for bit, with time advancing
    assert src.latest is first and src.counts()["repeated"] == 5
    mc._bodies = {"arm": _body(p, pose_of(0.1, 0.2 + 1e-6, R0, base)[1])}  # moved 1 µrad
    moved = src.poll()
    assert moved is not None and moved.frame == 2 and moved.pose.ok
    mc._bodies = {"arm": _body(tuple(1.5 * np.asarray(p)), q)}
    far = src.poll()
    assert far is not None and far.frame == 3 and not far.pose.ok
    assert src.counts()["implausible"] == 1 and far.pose.radius_m == pytest.approx(1.5 * R0)


def test_arrival_gaps_are_counted_against_the_median_interval() -> None:
    """Frames every 5 ms, then one 30 ms interval (five frames lost on the way): one gap, the
    longest interval 30 ms; intervals within twice the median are no gap."""
    base = BaseFrame()
    times = [0.005 * k for k in range(20)] + [0.095 + 0.03 + 0.005 * k for k in range(10)]
    clock = iter(times)
    mc = FakeMotionCapture(base, moving)
    mc.waitForNextFrame = lambda: None
    src = MocapSource(mc, "arm", base, R0, now=lambda: next(clock))
    for k in range(len(times)):
        mc._bodies = {"arm": _body(*pose_of(0.001 * k, 0.0, R0, base))}
        assert src.poll() is not None
    c = src.counts()
    assert c["gaps"] == 1 and c["max_interval_s"] == pytest.approx(0.03, abs=1e-9)
    assert c["frames"] == len(times)


def _body(p: Any, q: Any) -> Any:
    from tests.mocap_fake import Quaternion, RigidBody

    return RigidBody("arm", np.asarray(p, dtype=np.float32), Quaternion(*np.float32(q)))


class _Rebased(Hold):
    """The hold, with the fake's scenario clock started at the run's first step."""

    def __init__(self, mc: FakeMotionCapture) -> None:
        super().__init__()
        self.mc = mc

    def command(self, step: int, time_s: float, meas: Any) -> tuple[Any, dict[str, Any]]:
        if step == 0:
            self.mc.rebase()
        return super().command(step, time_s, meas)


def _hold(cell: Any, cfg: Any, steps: int, mc: FakeMotionCapture | None = None) -> tuple[Any, Any]:
    """A supervised real-time hold run on a new backend of ``cell``, which is then closed;
    (log, last measurement). With ``mc`` its scenario times count from the run's first step."""
    backend = cell.backend()
    sup = Supervisor(SupervisorConfig(max_pressure_bar=cfg.safety.max_pressure_bar))
    policy = Hold() if mc is None else _Rebased(mc)
    with cell:
        log = run(backend, policy, steps, HOLD_BAR, 0.2, supervisor=sup)
        return log, backend.receive(time.perf_counter() + 0.01)


def _cell(cfg: Any, mc: FakeMotionCapture, base: BaseFrame) -> Any:
    opts = {"system": "vicon", "body": "arm", "latency_s": 0.002, "port": cfg.net.port}
    opts["base"] = base.model_dump()
    return mocap_cell(cfg, connect=lambda system, host, timeout, extra: mc, **opts)


def test_live_path_takes_the_angles_from_the_capture_system() -> None:
    """Hold run on the virtual board: the measured angles and radius are the fake capture
    system's (a known 0.5 Hz sine, R0), not the board's own frames, with increasing frame
    numbers; a 40 ms occlusion (8 frames at 200 Hz, 0.3 s into the run) is counted and
    reported."""
    base = _bases()[1]
    with served_board() as s:
        mc = FakeMotionCapture(
            base, lambda t: (0.3 * math.sin(math.pi * t), -0.1),
            occluded=lambda t: 0.2975 < t < 0.3375,
        )  # fmt: skip
        cell = _cell(s.cfg, mc, base)
        log, last = _hold(cell, s.cfg, 50, mc)
    assert not log.stopped, log.events
    m = log.measured
    ok = m["valid"] > 0
    # steps whose frame did not advance (the fake's thread starved by host load) are flagged
    # stale by the supervisor; most steps see a new frame
    assert ok.mean() > 0.5 and np.all(np.diff(m["frame"][ok]) > 0)
    expected = 0.3 * np.sin(np.pi * m["frame"][ok] * mc.dt)  # frame k is the fake's k-th
    np.testing.assert_allclose(m["alpha_rad"][ok], expected, atol=F32_TOL)
    np.testing.assert_allclose(m["beta_rad"][ok], -0.1, atol=F32_TOL)
    assert np.ptp(m["alpha_rad"][ok]) > 0.3  # the sine, not the twin resting at its hold
    age = last.time_s - last.capture_time_s  # the stated latency, plus up to a frame (5 ms)
    assert last.valid and 0.002 <= age <= 0.002 + 0.005 + 0.02  # (+ scheduling slack)
    assert last.radius_m == pytest.approx(R0, abs=F32_TOL)
    report = cell.realtime_report()
    cap = report["capture"]
    assert cap["occluded"] == 8 and cap["frames"] == cell.source.frames > 100
    assert cap["repeated"] == 0 and cap["library_errors"] == 0 and not cell.source.alive
    assert report["steps"] >= 50  # the link's timing beside it, as in metrics.json


@pytest.mark.parametrize("fault", ["silent", "frozen"])
def test_a_silent_or_frozen_capture_system_ends_in_a_protective_stop(fault: str) -> None:
    """From 0.8 s on, frames stop coming (silent), or keep coming at 200 Hz with the pose
    repeated bit for bit (frozen: a stalled tracker). Either way the frame number stays, and
    the supervisor stops on stale frames within its hold time (0.15 s) + a step + 0.05 s slack
    after the last new pose arrived: the reaction and bound of the capture-stream rows of the
    fault matrix ("capture stream silent", "capture stream frozen")."""
    base = BaseFrame()
    with served_board() as s:
        mc = FakeMotionCapture(base, moving, **{f"{fault}_after_s": 0.8})
        cell = _cell(s.cfg, mc, base)
        log, _ = _hold(cell, s.cfg, 60, mc)
        last = cell.source.latest
        mc.wake.set()  # a silent fake blocks its thread until woken
    t = stop_time(log)
    assert log.stopped and t is not None, log.events
    last_rx = float(np.max(log.measured["capture_time_s"])) + 0.002  # + the stated latency
    assert last_rx < t <= last_rx + 0.15 + 0.02 + 0.05, (t, last_rx)
    stop = [e for e in log.events if e["kind"] == "protective_stop"]
    assert "stale" in stop[0]["detail"], log.events
    assert last is not None and last.frame == mc.k0 + 160  # 0.8 s at 200 Hz
    repeated = cell.source.counts()["repeated"]
    assert repeated > 10 if fault == "frozen" else repeated == 0  # frames did keep coming


def test_bad_options_name_the_field() -> None:
    from softarm.simconfig import load_config

    cfg = load_config()
    with pytest.raises(ValueError, match="body"):
        mocap_cell(cfg, connect=lambda *a: None, system="vicon")
    with pytest.raises(ValueError, match="latency_s"):
        mocap_cell(cfg, connect=lambda *a: None, system="vicon", body="a", latency_s=3)
    with pytest.raises(ValueError, match=r"base\.axes_quat"):
        mocap_cell(cfg, connect=lambda *a: None, system="x", body="a", base={"axes_quat": [1]})


def test_connect_failure_is_a_clear_error() -> None:
    from softarm.simconfig import load_config

    pytest.importorskip("motioncapture", reason="the mocap extra is not installed")
    with pytest.raises(ValueError, match="system=nonsense"):
        mocap_cell(load_config(), system="nonsense", body="arm", connect_timeout_s=2)


def _mock_pose(a: float, b: float, base: BaseFrame) -> str:
    p, q = pose_of(a, b, R0, base)
    return "arm(" + ",".join(f"{v:.7f}" for v in (*p, *q)) + ")"


def test_live_path_through_the_real_library_mock_system() -> None:
    """``system=mock`` of the installed library (its rigid body given as a string) serves one
    fixed pose, bit for bit: the run measures it to float32 precision in its first frame, then
    the repeats are counted and the stream is stale, a protective stop within the hold time
    (0.15 s) + a step + 0.05 s slack (as a stalled tracker); a body of another name (ours
    occluded) gives invalid frames and the supervisor stops on them."""
    pytest.importorskip("motioncapture", reason="the mocap extra is not installed")
    base = _bases()[1]
    a, b = math.radians(12.0), math.radians(-7.0)
    with served_board() as s:
        opts = {"system": "mock", "body": "arm", "port": s.cfg.net.port}
        opts |= {"base": base.model_dump(), "library_options": {"frequency": 200}}
        opts["library_options"]["rigid_bodies"] = _mock_pose(a, b, base)
        cell = mocap_cell(s.cfg, **opts)
        log, last = _hold(cell, s.cfg, 40)
        opts["library_options"] = {"rigid_bodies": "other" + _mock_pose(a, b, base)[3:]}
        hidden = mocap_cell(s.cfg, **opts)
        log2, _ = _hold(hidden, s.cfg, 40)
    ok = log.measured["valid"] > 0
    assert ok.sum() >= 1 and np.all(log.measured["frame"][ok] == 1)
    np.testing.assert_allclose(log.measured["alpha_rad"][ok], a, atol=F32_TOL * 10)
    np.testing.assert_allclose(log.measured["beta_rad"][ok], b, atol=F32_TOL * 10)
    assert last.radius_m == pytest.approx(R0, abs=1e-6)  # the mock's pose: 7 decimals
    t = stop_time(log)
    assert log.stopped and t is not None, log.events
    stop = [e for e in log.events if e["kind"] == "protective_stop"]
    assert "stale" in stop[0]["detail"], log.events
    first_rx = float(log.measured["capture_time_s"][ok][0])
    assert t <= max(first_rx, 0.0) + 0.15 + 0.02 + 0.05, (t, first_rx)
    assert cell.source.frames == 1 and cell.source.counts()["repeated"] > 10
    assert not np.any(log2.measured["valid"] > 0) and log2.stopped
    hid = hidden.source.counts()
    assert hid["occluded"] == hid["frames"] > 0 and hid["repeated"] == 0


def test_live_path_through_the_library_vrpn_client_and_a_simulated_vrpn_server() -> None:
    """The library's real network client (``system=vrpn``) against a VRPN tracker server in
    this process (``tests/vrpn_peer.py``) streaming a known 200 Hz pose trajectory: the run
    measures it to float32 precision (the library's type); when the server's body
    disappears, frames stop and the supervisor stops."""
    pytest.importorskip("motioncapture", reason="the mocap extra is not installed")
    from tests.vrpn_peer import VrpnTracker

    base = _bases()[2]
    beta = math.radians(-4.0)
    # The body vanishes vanish_s after the client connects. Connecting and the hold's reset
    # take about 1 s on a loaded 2-core machine, so 2.5 s leaves the 4 s hold well over 20
    # valid frames before the loss it must stop on.
    vanish_s = 2.5

    def alpha(t: float) -> float:
        return 0.25 * math.sin(2.0 * t)

    srv = VrpnTracker(
        "arm", lambda t: pose_of(alpha(t), beta, R0, base) if t < vanish_s else None, 200
    )
    try:
        with served_board() as s:
            opts = {"system": "vrpn", "hostname": srv.hostname, "body": "arm"}
            cell = mocap_cell(s.cfg, **opts, base=base.model_dump(), port=s.cfg.net.port)
            log, last = _hold(cell, s.cfg, 200)
        # closing the cell stopped the capture thread and released the library's client,
        # whose destructor closes its TCP connection: the server sees it end
        assert srv.disconnected.wait(2.0) and not cell.source.alive and cell.source.mc is None
        assert all(b.sock.fileno() == -1 for b in cell.backends)
    finally:
        srv.close()
    m = log.measured
    ok = m["valid"] > 0
    assert ok.sum() > 20 and np.all(np.diff(m["frame"][ok]) > 0)
    np.testing.assert_allclose(m["beta_rad"][ok], beta, atol=F32_TOL)
    sent = np.array([alpha(k / 200) for k in range(1, round(vanish_s * 200) + 1)])  # all sent
    gap = np.min(np.abs(m["alpha_rad"][ok][:, None] - sent[None, :]), axis=1)
    assert np.all(gap < F32_TOL) and np.ptp(m["alpha_rad"][ok]) > 0.1  # (poses 2.5 mrad apart)
    assert srv.sent > 100 and cell.source.frames > 50
    assert last.radius_m == pytest.approx(R0, abs=F32_TOL)
    assert log.stopped and any("motion capture lost" in e["detail"] for e in log.events)


def test_a_rejected_frame_hands_on_no_radius() -> None:
    """The supervisor passes a good frame's radius on and clears it (NaN) with the angles when
    it rejects a frame (here stale: the same frame number again)."""
    import dataclasses

    from softarm.backends.base import Measurement

    sup = Supervisor()
    m = Measurement(
        tick=0, time_s=0.0, frame=1, capture_time_s=0.0, alpha_rad=0.1, beta_rad=0.0,
        valid=True, radius_m=0.35,
    )  # fmt: skip
    assert sup.observe(m).radius_m == 0.35
    seen = sup.observe(dataclasses.replace(m, tick=20, time_s=0.02))
    assert not seen.valid and math.isnan(seen.radius_m)
