r"""Norm-optimal serial iterative learning control (paper Sec. V-B).

Modules
-------
lifted
    Lifted Toeplitz model of a discrete SISO system, the one-sample alignment, axis interleaving.
weights
    Validated weights :math:`W_e, W_{\Delta u}, W_{\dot u}` and the derivative operator D.
norm_optimal
    Dense closed-form update (Cholesky, factored once).
structured
    Long-horizon update via the banded LQ/KKT system (equals the dense one).
certificate
    ρ and σ_max of :math:`Q - L P_{true}` over a set of plants, predicted fixed point.
driver
    Durable learning driver with certificate check, bad-trial skipping, clamping, divergence guard.
dropout
    Lost-frame guard: no learning signal where a lost frame's predicted kick exceeds the error.

Learning uses measurements and a nominal model only; it never imports the simulated arm.
"""

from softarm.ilc.certificate import (
    Certificate,
    CertificateError,
    PlantCertificate,
    certify,
    certify_plant,
)
from softarm.ilc.driver import (
    AxisProblem,
    DriverConfig,
    LearningAborted,
    LearningDriver,
    LearningState,
    RunDirectoryExists,
    TrialOutcome,
)
from softarm.ilc.lifted import (
    DiscreteSISO,
    closed_loop_example,
    deinterleave,
    input_window,
    interleave,
    interleave_permutation,
    interleaved_lifted,
    lifted_matrix,
    markov_parameters,
    output_window,
    serial_disturbance,
    settling_samples,
)
from softarm.ilc.norm_optimal import ILCSolver, NormOptimalILC
from softarm.ilc.structured import StructuredNormOptimalILC
from softarm.ilc.weights import ILCWeights, Weight, WeightError, difference_operator

__all__ = [
    "AxisProblem",
    "Certificate",
    "CertificateError",
    "DiscreteSISO",
    "DriverConfig",
    "ILCSolver",
    "ILCWeights",
    "LearningAborted",
    "LearningDriver",
    "LearningState",
    "NormOptimalILC",
    "PlantCertificate",
    "RunDirectoryExists",
    "StructuredNormOptimalILC",
    "TrialOutcome",
    "Weight",
    "WeightError",
    "certify",
    "certify_plant",
    "closed_loop_example",
    "deinterleave",
    "difference_operator",
    "input_window",
    "interleave",
    "interleave_permutation",
    "interleaved_lifted",
    "lifted_matrix",
    "markov_parameters",
    "output_window",
    "serial_disturbance",
    "settling_samples",
]
