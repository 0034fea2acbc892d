"""Benchmark: one-step accuracy of the lost-frame prediction (softarm.control.predictor).

For every valid sample k of a run's final learnt cycle (``RUN/joint/final_cycle.h5``) whose
history k-7..k is valid, the angle the predictor would feed if frame k were lost (from the
recorded angles and the commanded Δp − Δp_ff before k, at the logged p̄ and m) is compared with
the measured one, and so is the stale angle y_{k-1}. The model is ``RUN/identify/model.json``
(``--model`` for a run without one, e.g. a warm-started point), the latency
``control.measurement_delay_s`` of ``RUN/config.yaml``.

    python benchmarks/predictor_accuracy.py RUN [RUN ...] [--model MODEL] [--json OUT]

The committed result: ``runs/pick_and_place`` (``softarm pick-and-place --trials 50``) and the
sweep's ``runs/cycle_sweep/cycle_1.80`` with ``--model runs/cycle_sweep/cycle_2.78/identify/
model.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from softarm.config import load_stack_config
from softarm.control.feedback import FeedbackConfig
from softarm.control.predictor import prediction_coefficients
from softarm.model.lpv import LPVModel

RESULT = Path(__file__).parent / "results" / "predictor_accuracy.json"


def errors(run: Path, model: LPVModel) -> dict[str, Any]:
    """Predicted and stale one-step errors [deg] per axis: RMS, max and the count."""
    cfg = load_stack_config(run / "config.yaml", other_sections=("twin",))
    fb = FeedbackConfig(measurement_delay_s=cfg.control.measurement_delay_s)
    out: dict[str, Any] = {}
    with h5py.File(run / "joint" / "final_cycle.h5") as f:
        ok = f["measured/valid"][:] > 0.5
        pbar, mass = f["info/pbar_bar"][:], f["info/mass_kg"][:]
        for axis in ("alpha", "beta"):
            y = f[f"measured/{axis}_rad"][:]
            u = f[f"info/dp_{axis}_bar"][:] - f[f"info/ff_{axis}_bar"][:]
            pred, stale = [], []
            for k in range(8, y.size):
                if not ok[k - 7 : k + 1].all():
                    continue
                a, b = prediction_coefficients(model, fb, axis, pbar[k], mass[k])
                n = a.size
                pred.append(-a @ y[k - 1 :: -1][:n] + b @ u[k - 1 :: -1][:n] - y[k])
                stale.append(y[k - 1] - y[k])
            p, s = np.degrees(pred), np.degrees(stale)
            out[axis] = {
                "predicted_rms_deg": float(np.sqrt(np.mean(p**2))),
                "predicted_max_deg": float(np.max(np.abs(p))),
                "stale_rms_deg": float(np.sqrt(np.mean(s**2))),
                "stale_max_deg": float(np.max(np.abs(s))),
                "samples": int(p.size),
            }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--model", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=RESULT)
    a = ap.parse_args()
    rows = []
    for run in a.runs:
        own = run / "identify" / "model.json"
        model = LPVModel.load(own if own.is_file() or a.model is None else a.model)
        cycle = json.loads((run / "metrics.json").read_text())["cycle_time_s"]
        rows.append({"cycle_time_s": cycle, **errors(run, model)})
        print(f"{cycle:.2f} s: {rows[-1]}", flush=True)
    doc = {
        "benchmark": "one-step accuracy of the lost-frame prediction on a run's final cycle",
        "what": __doc__.split("\n\n")[1].replace("\n", " "),
        "runs": rows,
    }
    a.json.write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
