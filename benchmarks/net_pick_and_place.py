"""Pick-and-place over the link in real time against the in-process run (issue #15 acceptance).

1. **Learn in simulated time** (in-process, seed 0): ``softarm pick-and-place --trials 0``, the
   whole pipeline up to the joint correction (33 iterations), unless ``--learnt RUN`` names such
   a run already.
2. **Over the link**, seeds ``--net-seeds`` (default 0-3): ``softarm sim-server --seed S`` in
   its own process on loopback, and ``softarm pick-and-place --backend net --model
   RUN/identify/model.json --warm-start-from RUN --iterations 3 --trials 20`` in another, in
   real time (the 50 Hz loop paced by the wall clock and phased to the board's frames, both
   loops at SCHED_FIFO ``--priority``): 3 joint-learning iterations from the learnt correction,
   then 20 consecutive trials. The learning updates run between trials (after a trial's run,
   before the next reset), never in the 50 Hz loop.
3. **In-process reference**, seeds ``--seeds`` (default 0-19): the same command on the twin in
   simulated time, niced by ``--nice``. Their spread is the yardstick: per headline figure the
   range, the 5-95 % band and the chance 2/(n+1) that one more seed falls outside the range
   (:mod:`seed_spread`); per link seed whether it is inside the range and its rank among the
   seeds; and the permutation p-value that the link seeds sit higher than the in-process ones.
   With 5 seeds a sixth sample falls outside their range with probability 1/3 per figure, so 20
   are run (0.095).

Both use ``pick_and_place.iteration0_trials=0`` (the uncorrected trials are not part of this
comparison). Success over the link is the sim-server's verdict (the twin judges each object
trial when its setpoints stop; it is in the server's summary, never sent to the stack), joined
to the stack's trial records by trial index. Writes ``benchmarks/results/net_pick_and_place.json``
with successes, the (E), post-(E) and whole-cycle errors [deg], deadline misses, loop and
end-to-end latency percentiles, the server's counts, the load average, and the in-process figures
of every seed with their spread.

Run: ``python benchmarks/net_pick_and_place.py [--learnt RUN] [--work DIR]`` (about 40 minutes
on 2 idle cores with ``--learnt``, of which 14 in real time; the learning adds about 7). With
``--work DIR``, each run's figures are kept as ``DIR/local_seedS.json`` / ``DIR/net_seedS.json``
and a later call reads them instead of running again (runs can be split over calls). Both
kinds of run keep each trial's signals (``RUN/trials/signals``, over the link with the per-step
link timing), for ``benchmarks/link_step_by_step.py --link DIR/net_seedS --local
DIR/local_seedS``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import seed_spread
import sim_server

OUT = Path(__file__).parent / "results" / "net_pick_and_place.json"
COMMON = ["--set", "pick_and_place.iteration0_trials=0"]
AXES = ("alpha", "beta")


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "softarm.cli", *args]


def _check(cmd: list[str], nice: int = 0) -> None:
    res = subprocess.run(
        cmd, capture_output=True, text=True, env=os.environ,
        preexec_fn=(lambda: os.nice(nice)) if nice else None,
    )  # fmt: skip
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({res.returncode}): {res.stderr[-2000:]}")


def _records(run: Path, kind: str) -> list[dict[str, Any]]:
    return [json.loads(x) for x in (run / kind).read_text().splitlines() if x.strip()]


def figures(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Successes and errors [deg] of trial records (the score in ``success``/``cause``)."""
    ok = [r for r in records if r["success"]]
    causes: dict[str, int] = {}
    for r in records:
        if not r["success"]:
            c = "unscored" if r["success"] is None else str(r["cause"])
            causes[c] = causes.get(c, 0) + 1

    def worst(key: str, rs: list[dict[str, Any]]) -> dict[str, float | None]:
        return {a: max((r[key][a] for r in rs), default=None) for a in AXES}

    def mean(key: str, rs: list[dict[str, Any]]) -> dict[str, float | None]:
        return {a: (sum(r[key][a] for r in rs) / len(rs) if rs else None) for a in AXES}

    return {
        "trials": len(records),
        "successes": len(ok),
        "failures": causes,
        "eject_max_error_deg_worst": worst("eject_max_error_deg", ok),
        "eject_max_error_deg_mean": mean("eject_max_error_deg", ok),
        "post_eject_max_error_deg_worst": worst("post_eject_max_error_deg", ok),
        "cycle_rms_error_deg_mean": mean("rms_error_deg", records),
        "cycle_max_error_deg_worst": worst("max_error_deg", records),
        "tripped": sum(bool(r["tripped"]) for r in records),
        "detected": sorted({d for r in records for d in r["detected"]}),
    }


def run_figures(run: Path) -> dict[str, Any]:
    """The trials' and the joint-learning trials' figures of a run directory (the joint ones:
    the learnt correction's first trial, then one after each of the updates)."""
    return {
        "trials": figures(_records(run, "trials/manifest.jsonl")),
        "joint_learning_trials": figures(_records(run, "joint/iterations.jsonl")),
    }


def _score(run: Path, scores: list[dict[str, Any]]) -> None:
    """Write the server's verdicts into the run's records (by trial index), in place."""
    by_index = {s["trial"]: s for s in scores}
    for kind in ("trials/manifest.jsonl", "joint/iterations.jsonl"):
        recs = _records(run, kind)
        for r in recs:
            s = by_index.get(r["index"])
            r["success"] = None if s is None else s["success"]
            r["cause"] = None if s is None else s["cause"]
            r["score_source"] = "sim-server twin judgement" if s else None
        (run / kind).write_text("".join(json.dumps(r) + "\n" for r in recs))


def over_the_link(args: argparse.Namespace, learnt: Path, seed: int, work: Path) -> dict[str, Any]:
    """One real-time run over loopback against a sim-server of twin seed ``seed``."""
    run = work / f"net_seed{seed}"
    load_before = os.getloadavg()[0]
    server, _ = sim_server.start(
        "--seed", str(seed), "--set", f"net.port={args.port}",
        "--set", f"net.rt_priority={args.priority}",
    )  # fmt: skip
    t0 = time.perf_counter()
    try:
        _check(
            _cli(
                "pick-and-place", "--backend", "net", "--backend-option", f"port={args.port}",
                "--set", f"net.rt_priority={args.priority}", "--seed", str(seed),
                *_task(args, learnt), "--out", str(run),
            )
        )  # fmt: skip
    finally:
        server.terminate()
        out, _ = server.communicate(timeout=60)
    summary = json.loads(out.strip().splitlines()[-1])
    _score(run, summary["scores"])
    metrics = json.loads((run / "metrics.json").read_text())
    return {
        **run_figures(run),
        "realtime": metrics.get("realtime"),
        "wall_s": round(time.perf_counter() - t0, 1),
        "load_average_1min": {"before": load_before, "after": os.getloadavg()[0]},
        "server": {k: v for k, v in summary.items() if k != "scores"},
    }


def _task(args: argparse.Namespace, learnt: Path) -> list[str]:
    return [
        "--model", str(learnt / "identify" / "model.json"), "--warm-start-from", str(learnt),
        "--iterations", str(args.iterations), "--trials", str(args.trials), *COMMON,
    ]  # fmt: skip


def in_process(args: argparse.Namespace, learnt: Path, seed: int, work: Path) -> dict[str, Any]:
    """The same task on the twin in simulated time, seed ``seed``."""
    run = work / f"local_seed{seed}"
    signals = ["--set", "pick_and_place.trial_signals=true"]  # for link_step_by_step.py
    _check(
        _cli(
            "pick-and-place", "--seed", str(seed), *_task(args, learnt), *signals,
            "--out", str(run),
        ),
        nice=args.nice,
    )  # fmt: skip
    return run_figures(run)


HEADLINE = (
    "eject_max_error_deg_worst", "post_eject_max_error_deg_worst", "cycle_rms_error_deg_mean",
    "cycle_max_error_deg_worst",
)  # fmt: skip


def headline(trials: dict[str, Any]) -> dict[str, float]:
    """The trials' headline figures by name (``successes`` and ``KEY_axis`` [deg])."""
    out = {"successes": float(trials["successes"])}
    for key in HEADLINE:
        for a in AXES:
            if trials[key][a] is not None:
                out[f"{key}_{a}"] = float(trials[key][a])
    return out


def spread(local: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """Per headline figure, its spread over the in-process seeds (:func:`seed_spread.band`)."""
    rows = [headline(f["trials"]) for f in local.values()]
    return {k: seed_spread.band([r[k] for r in rows if k in r]) for k in rows[0]}


def compare(local: dict[int, dict[str, Any]], net: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """Per headline figure: each link seed's place among the in-process seeds
    (:func:`seed_spread.placement`), how many link seeds are inside the range, and the
    permutation p-value that the link seeds sit higher than the in-process ones."""
    ref = [headline(f["trials"]) for f in local.values()]
    runs = {s: headline(m["trials"]) for s, m in net.items()}
    out: dict[str, Any] = {}
    for k in ref[0]:
        values = [r[k] for r in ref if k in r]
        per = {f"seed{s}": seed_spread.placement(r[k], values) for s, r in runs.items() if k in r}
        group = [r[k] for r in runs.values() if k in r]
        out[k] = {
            "link_seeds": per,
            "inside": f"{sum(p['inside'] for p in per.values())}/{len(per)}",
            "p_value_link_higher": (
                round(seed_spread.shift_p_value(group, values), 4)
                if group and len(set(values + group)) > 1
                else None
            ),
        }
    return out


def paired(local: dict[int, dict[str, Any]], net: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """Per link seed that is also an in-process seed: link − in-process of each headline figure,
    beside the in-process range's width (max − min). The board keeps the twin's noise
    realisation, so link seed S is in-process seed S plus what the link changes (its timing
    events, the time between trials); where seed S bounds the in-process range, the range test
    above flags a difference of any sign on one side, and this is the comparison to read."""
    ref = [headline(f["trials"]) for f in local.values()]
    out: dict[str, Any] = {}
    for s in sorted(set(net) & set(local)):
        a, b = headline(net[s]["trials"]), headline(local[s]["trials"])
        out[f"seed{s}"] = {
            k: {
                "link_minus_in_process": round(a[k] - b[k], 4),
                "in_process_range_width": round(
                    max(r[k] for r in ref if k in r) - min(r[k] for r in ref if k in r), 4
                ),
            }
            for k in a
            if k in b
        }
    return out


def _cached(path: Path, make: Any) -> dict[str, Any]:
    """``make()``'s figures, kept in ``path``; read from it when it exists (``--work`` reuse)."""
    if path.is_file():
        return dict(json.loads(path.read_text()))
    out = make()
    path.write_text(json.dumps(out, indent=1) + "\n")
    return dict(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--learnt", type=Path, help="a finished `pick-and-place --trials 0` run")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--iterations", type=int, default=3)
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(20)))
    ap.add_argument("--net-seeds", type=int, nargs="*", default=[0, 1, 2, 3])
    ap.add_argument("--nice", type=int, default=5, help="niceness of the in-process runs")
    ap.add_argument("--port", type=int, default=47871)
    ap.add_argument("--priority", type=int, default=50)
    ap.add_argument("--work", type=Path, help="directory of the runs (default: a temporary one)")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="net_pick_and_place_"))
    work.mkdir(parents=True, exist_ok=True)
    learnt = args.learnt
    if learnt is None:
        learnt = work / "learn"
        if not (learnt / "metrics.json").is_file():
            _check(_cli("pick-and-place", "--trials", "0", "--seed", "0", "--out", str(learnt)))
    net = {
        s: _cached(work / f"net_seed{s}.json", lambda s=s: over_the_link(args, learnt, s, work))
        for s in args.net_seeds
    }
    local = {
        s: _cached(work / f"local_seed{s}.json", lambda s=s: in_process(args, learnt, s, work))
        for s in args.seeds
    }
    result = {
        "command": "python benchmarks/net_pick_and_place.py",
        "cpus": os.cpu_count(),
        "task": {
            "trials": args.trials,
            "joint_iterations_in_real_time": args.iterations,
            "learnt_beforehand": "pick-and-place --trials 0 --seed 0 (simulated time)",
            "overrides": COMMON[1::2],
            "in_process_niceness": args.nice,
        },
        "over_the_link": {f"seed{s}": m for s, m in net.items()},
        "in_process": {f"seed{s}": m for s, m in local.items()},
        "in_process_spread_over_seeds": spread(local),
        "link_against_in_process": compare(local, net),
        "link_minus_same_seed_in_process": paired(local, net),
    }
    print(json.dumps(result["link_against_in_process"], indent=1))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
