"""Speed of the twin against the MuJoCo peer, with the per arm-tick cost against its bound,
into ``benchmarks/results/twin_speed.json``.

    PYTHONPATH=src python benchmarks/twin_speed.py [--repeats 7] [--out FILE]

The ratios come from one :func:`softarm.bench.run_benchmarks` run (single trial, a batch of 64
arms and the ``soft-robotic-arm`` peer timed side by side, medians over the repeats, the same
figures as ``softarm bench``); the per arm-tick CPU costs and the arithmetic bound from
``benchmarks/twin_profile.py`` (minimum over repeats, one thread).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from softarm.bench import run_benchmarks
from softarm.simconfig import load_config
from twin_profile import CENSUS, batch_ns, bound_ns, single_ns


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results/twin_speed.json")
    a = ap.parse_args()
    cfg = load_config()
    res = run_benchmarks(cfg, 0, 20.0, 64, a.repeats, peer=True)
    full, kern = single_ns(cfg, 4.0)
    prof = {
        "batch_ns_per_arm_tick": batch_ns(cfg, 16, 4.0),
        "single_ns_per_tick": full,
        "single_kernel_ns_per_tick": kern,
        "bound_ns_per_arm_tick": bound_ns(),
        "census_per_tick": CENSUS,
    }
    prof["batch_over_bound"] = prof["batch_ns_per_arm_tick"] / prof["bound_ns_per_arm_tick"]
    res["cost_per_arm_tick"] = prof
    res["machine"]["load_average_1min_end"] = os.getloadavg()[0]
    a.out.write_text(json.dumps(res, indent=2) + "\n")
    for k in ("single_over_peer_ratio", "batch_over_peer_ratio"):
        print(f"{k}: {res.get(k)}")
    print(json.dumps(prof, indent=2))


if __name__ == "__main__":
    main()
