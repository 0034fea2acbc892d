"""The release feedforward's delay estimate across the stages of a pick-and-place run.

The joint learning starts from the configured belief (``pick_and_place.release_delay_s``) and
updates it every iteration (:mod:`softarm.control.release_timing`); ``joint/release_timing.json``
keeps the last estimate, which the trials use fixed (so a resumed trial stage runs exactly as
an uninterrupted one).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from softarm.control.release_timing import ReleaseTiming
from softarm.store import read_json_object
from softarm.tasks.release_sync import load_reference


def release_timing(cfg: Any, saved: Path | None = None) -> ReleaseTiming | None:
    """None without ``pick_and_place.release_ff``; the estimate in ``saved`` (fixed) if that
    file exists, else a new one from the belief (updated by the trials)."""
    pp = cfg.pick_and_place
    if not pp.release_ff:
        return None
    doc = read_json_object(saved) if saved is not None else None
    if doc is not None and isinstance(doc.get("delay_s"), (int, float)):
        ref = doc.get("load_offset_kg")
        load = load_reference(cfg, float(ref) if isinstance(ref, (int, float)) else None)
        if load is not None and not load.frozen:  # learnt without it: the believed load
            load = None
        return ReleaseTiming(float(doc["delay_s"]), frozen=True, load=load)
    return ReleaseTiming(pp.release_delay_s, load=load_reference(cfg))


def timing_record(timing: ReleaseTiming) -> dict[str, Any]:
    """``joint/release_timing.json``: the estimate [s], the belief it started from, the updates;
    with the measured load (:mod:`softarm.control.release_load`) its learnt offset [kg] and the
    offsets it was learnt from."""
    first = timing.history[0]["delay_before_s"] if timing.history else timing.delay_s
    doc: dict[str, Any] = {"delay_s": timing.delay_s, "belief_s": first, "updates": timing.history}
    if timing.load is not None:
        doc["load_offset_kg"] = timing.load.reference()
        doc["load_offsets_kg"] = list(timing.load.offsets_kg)
    return doc
