"""Child process for the SIGKILL test: a two-axis learning run with a cheap deterministic trial.

Usage: ``python driver_child.py RUN_DIR N_TRIALS DELAY_S RESUME(0|1)``. Not collected by pytest.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from ilc_cases import DT, N, serial_output, smooth_reference

from softarm.ilc import (
    AxisProblem,
    DriverConfig,
    ILCWeights,
    LearningDriver,
    NormOptimalILC,
    StructuredNormOptimalILC,
    TrialOutcome,
    certify,
    closed_loop_example,
    lifted_matrix,
    output_window,
)

NOMINAL = closed_loop_example(20.0, 0.02, DT, "nominal")
TRUE = {
    "alpha": closed_loop_example(24.0, 0.026, DT, "alpha true"),
    "beta": closed_loop_example(16.0, 0.016, DT, "beta true"),
}
WEIGHTS = {
    "alpha": ILCWeights.create(N, DT, 1.0, 1e-2, 1e-5),
    "beta": ILCWeights.create(N, DT, np.linspace(0.5, 1.5, N), 2e-2, 0.0),
}
R = {"alpha": smooth_reference(), "beta": -0.5 * smooth_reference()}
P_TRUE = {k: lifted_matrix(s, N) for k, s in TRUE.items()}
# A repetitive disturbance the feedback cannot see (e.g. an unmodelled coupling) [rad].
BUMP = np.radians(2.0) * np.sin(np.linspace(0.0, 3.0 * np.pi, N))


def build(run_dir: str, n_trials: int, delay: float, resume: bool) -> LearningDriver:
    solvers = {
        "alpha": NormOptimalILC.from_system(NOMINAL, WEIGHTS["alpha"]),
        "beta": StructuredNormOptimalILC(NOMINAL, WEIGHTS["beta"]),
    }
    certs = {}
    for k in solvers:
        Q, L = NormOptimalILC.from_system(NOMINAL, WEIGHTS[k]).learning_matrices()
        certs[k] = certify(Q, L, {TRUE[k].label: TRUE[k]})
    axes = {k: AxisProblem(output_window(R[k], N), solvers[k]) for k in solvers}

    def trial(correction: dict[str, np.ndarray], index: int) -> TrialOutcome:
        time.sleep(delay)
        out = {k: serial_output(P_TRUE[k], R[k], correction[k]) + BUMP for k in correction}
        mask = {k: np.abs(v) < np.radians(61.0) for k, v in out.items()}  # "saturation"
        return TrialOutcome(out, valid=True, mask=mask)

    cfg = DriverConfig(n_trials=n_trials, correction_bound=0.4)
    return LearningDriver(axes, trial, run_dir, cfg, certs, resume=resume)


if __name__ == "__main__":
    run_dir, n_trials, delay, resume = sys.argv[1:5]
    build(run_dir, int(n_trials), float(delay), resume == "1").run()
