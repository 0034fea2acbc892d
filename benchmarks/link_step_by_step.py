"""Trial by trial and step by step: a pick-and-place run over the link against the same run in
process (issue #15: where a link trial leaves the in-process one, and why).

Both runs must have written their trials' signals (``trials/signals/trial_IIII.h5``: always
over the link, with ``--set pick_and_place.trial_signals=true`` in process), with the same
seed, model and correction. Per trial it reports

* the link's timing events from the per-step records (``info/link_*``): steps whose state was
  not of the step's tick (the board late), whose frame did not advance by the nominal count
  (held or skipped), and whose setpoint was not first applied by the chunk starting at the
  step's tick (late, early or never);
* the measured α of the two runs: the difference at the first step, the first step where they
  differ by more than ``--threshold`` degrees, and the largest difference;
* the time between the trials over the link (board frames between two trials' first steps,
  beyond the settle and the trial itself; in process it is 0);
* the cycle RMS and max α of both runs [deg] (from the trial records).

Run: ``python benchmarks/link_step_by_step.py --link RUN_NET --local RUN_LOCAL --out JSON``
(seconds; reads files only).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np


def rates(run: Path) -> tuple[int, int, int, int]:
    """Inner ticks per step, frames per step, ticks per board chunk (one capture period) and
    the inner rate [Hz], from the run's ``config.yaml`` (``timing``, ``twin.mocap.rate_hz``)."""
    import yaml

    cfg = yaml.safe_load((run / "config.yaml").read_text())
    inner, outer = cfg["timing"]["inner_rate_hz"], cfg["timing"]["outer_rate_hz"]
    mocap = cfg["twin"]["mocap"]["rate_hz"]
    return inner // outer, mocap // outer, inner // mocap, inner


def _signals(run: Path, trial: int) -> dict[str, np.ndarray]:
    with h5py.File(run / "trials" / "signals" / f"trial_{trial:04d}.h5", "r") as f:
        out = {k: f["measured"][k][()] for k in ("alpha_rad", "frame")}
        out.update({k: f["info"][k][()] for k in f["info"] if k.startswith("link_")})
    return out


def _records(run: Path) -> list[dict[str, Any]]:
    lines = (run / "trials" / "manifest.jsonl").read_text().splitlines()
    return [r for r in map(json.loads, filter(None, lines)) if "trial" in r]


def timing_events(s: dict[str, np.ndarray], rate: tuple[int, int, int, int]) -> dict[str, Any]:
    """Steps (after step 0) with a link timing event, by kind, and all of them sorted
    (``rate``: :func:`rates`)."""
    ratio, frames_per_step, chunk, _ = rate
    n = s["alpha_rad"].size
    nominal = ratio * np.arange(n)
    late_state = np.nonzero(s["link_state_tick"] != nominal)[0]
    frames = np.nonzero(s["link_frame_advance"] != frames_per_step)[0]
    applied = s["link_ack_tick"] - nominal
    not_at_tick = np.nonzero(~(applied == chunk))[0]
    kinds = {"state_not_of_its_tick": late_state, "frame_not_advanced_nominally": frames}
    kinds["setpoint_not_applied_at_its_tick"] = not_at_tick
    rows = sorted({int(r) for v in kinds.values() for r in v if r > 0})
    return {**{k: [int(r) for r in v if r > 0] for k, v in kinds.items()}, "steps": rows}


def compare(link: Path, local: Path, threshold_deg: float) -> dict[str, Any]:
    """Per trial the comparison of the module docstring."""
    rl, rp = _records(link), _records(local)
    rate = rates(local)
    out, first_frames = [], []
    for i in range(min(len(rl), len(rp))):
        a, b = _signals(link, i), _signals(local, i)
        d = np.degrees(a["alpha_rad"] - b["alpha_rad"])
        big = np.nonzero(np.abs(d) > threshold_deg)[0]
        first_frames.append(float(a["frame"][0]))
        ev = timing_events(a, rate)
        out.append(
            {
                "trial": i,
                "link_timing_event_steps": ev["steps"],
                "link_timing_events": {k: v for k, v in ev.items() if k != "steps"},
                "alpha_diff_step0_deg": round(float(d[0]), 5),
                "first_step_over_threshold": int(big[0]) if big.size else None,
                "max_abs_alpha_diff_deg": round(float(np.nanmax(np.abs(d))), 5),
                "bit_identical_alpha": bool(np.array_equal(a["alpha_rad"], b["alpha_rad"])),
                "cycle_rms_alpha_deg": [r["rms_error_deg"]["alpha"] for r in (rl[i], rp[i])],
                "cycle_max_alpha_deg": [r["max_error_deg"]["alpha"] for r in (rl[i], rp[i])],
            }
        )
    per_trial = np.diff(first_frames)
    nominal = np.diff([float(_signals(local, i)["frame"][0]) for i in range(len(out))])
    for rec, extra in zip(out[1:], per_trial - nominal, strict=True):
        rec["time_between_trials_s"] = round(float(extra) * rate[2] / rate[3], 3)
    quiet = [r for r in out if not r["link_timing_event_steps"]]
    eventful = [r for r in out if r["link_timing_event_steps"]]

    def onset(r: dict[str, Any]) -> bool:
        """The divergence starts at or after the first timing event (or never)."""
        f = r["first_step_over_threshold"]
        return f is None or f >= r["link_timing_event_steps"][0]

    return {
        "threshold_deg": threshold_deg,
        "trials": len(out),
        "without_timing_events": len(quiet),
        "without_timing_events_max_abs_alpha_diff_deg": max(
            (r["max_abs_alpha_diff_deg"] for r in quiet), default=None
        ),
        "without_timing_events_over_threshold": sum(
            r["first_step_over_threshold"] is not None for r in quiet
        ),
        "with_timing_events": len(eventful),
        "with_timing_events_divergence_not_before_first_event": sum(map(onset, eventful)),
        "per_trial": out,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--link", type=Path, required=True, help="the run over the link")
    ap.add_argument("--local", type=Path, required=True, help="the same run in process")
    ap.add_argument("--threshold", type=float, default=0.3, help="divergence threshold [deg]")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    res = {
        "command": "python benchmarks/link_step_by_step.py",
        **compare(args.link, args.local, args.threshold),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=1) + "\n")
    print(json.dumps({k: v for k, v in res.items() if k != "per_trial"}, indent=1))


if __name__ == "__main__":
    main()
