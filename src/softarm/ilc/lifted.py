r"""Lifted (trial-domain) description of a discrete SISO system, and its alignment conventions.

A discrete single-input single-output system sampled at :math:`T_s` (50 Hz in the paper)

.. math::

    x_{k+1} = A x_k + B u_k, \qquad y_k = C x_k + D u_k

maps a trial of :math:`N` input samples :math:`u = [u_0, \dots, u_{N-1}]^T` to outputs.

Alignment (the one-sample shift of the paper)
---------------------------------------------
The paper's lifted matrix has :math:`CB` on its diagonal. For a strictly proper plant
(:math:`D = 0`, as from an exact ZOH discretisation of a strictly proper closed loop), input
sample :math:`k` first appears in output sample :math:`k+1`. The lifted *output* vector is therefore
the window shifted by one sample, while the lifted *input* vector is not shifted:

.. math::

    \hat u = [u_0, \dots, u_{N-1}]^T, \qquad \hat y = [y_1, \dots, y_N]^T, \qquad
    \hat y = P \hat u + \hat d, \qquad P_{ij} = C A^{i-j} B \ (i \ge j),

with :math:`\hat d_i = C A^{i+1} x_0` the free response. A trial therefore needs :math:`N + 1`
measured output samples :math:`y_0, \dots, y_N`; :func:`output_window` drops :math:`y_0` (which no
input of the trial can influence) and :func:`input_window` keeps :math:`u_0, \dots, u_{N-1}`.

In the serial architecture the closed-loop input is reference + correction,
:math:`r_k + u_k`, so the lifted error is :math:`\hat e = \hat r_{\mathrm{out}} - \hat y` with
:math:`\hat r_{\mathrm{out}} = [r_1, \dots, r_N]` (``output_window(r)``), while the repetitive
disturbance is :math:`\hat d = P [r_0, \dots, r_{N-1}] + \text{free response}`
(:func:`serial_disturbance`). The paper's ``y = P u + P y_SP`` is this relation with the two
windows written with the same symbol.

With ``shift=0`` the unshifted convention :math:`\hat y = [y_0, \dots, y_{N-1}]` and diagonal
:math:`D` is available for plants with direct feedthrough.

Two axes
--------
The paper interleaves the axes, :math:`[\alpha_0, \beta_0, \alpha_1, \beta_1, \dots]`, giving a
:math:`2N \times 2N` matrix. Since :math:`\alpha` and :math:`\beta` are decoupled, the permutation
:math:`\Pi` of :func:`interleave_permutation` makes it block diagonal:
:math:`P_{\mathrm{int}} = \Pi \, \mathrm{blkdiag}(P_\alpha, P_\beta) \, \Pi^T`, i.e. two independent
:math:`N \times N` problems.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.linalg import expm, toeplitz

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]


@dataclass(frozen=True)
class DiscreteSISO:
    """Discrete SISO state-space system :math:`(A, B, C, D)` sampled at ``dt`` [s].

    Attributes
    ----------
    A, B, C : ndarray
        Shapes (n, n), (n, 1), (1, n).
    D : float
        Direct feedthrough (0 for a strictly proper plant).
    dt : float
        Sample time [s] (0.02 s at 50 Hz).
    label : str
        Free text naming the system (e.g. the LPV grid point it was evaluated at).
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: float
    dt: float
    label: str = ""

    def __post_init__(self) -> None:
        A = np.atleast_2d(np.asarray(self.A, dtype=float))
        n = A.shape[0]
        B = np.asarray(self.B, dtype=float).reshape(-1, 1)
        C = np.asarray(self.C, dtype=float).reshape(1, -1)
        if A.shape != (n, n) or B.shape != (n, 1) or C.shape != (1, n):
            raise ValueError(
                f"inconsistent SISO state space {self.label!r}: A {A.shape}, B {B.shape}, "
                f"C {C.shape}; expected (n, n), (n, 1), (1, n)"
            )
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a positive sample time [s], got {self.dt!r}")
        for name, m in (("A", A), ("B", B), ("C", C)):
            if not np.all(np.isfinite(m)):
                raise ValueError(f"{name} of system {self.label!r} contains non-finite values")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "C", C)
        object.__setattr__(self, "D", float(self.D))

    @property
    def order(self) -> int:
        """State dimension n."""
        return int(self.A.shape[0])


def closed_loop_example(
    kappa_eta: float = 20.0, T: float = 0.02, dt: float = 0.02, label: str = ""
) -> DiscreteSISO:
    r"""Paper's nominal closed loop per axis, :math:`\kappa\eta / (T s^2 + s + \kappa\eta)`, ZOH.

    Continuous states :math:`x = [y, \dot y]` (rad, rad/s), input the reference [rad]:
    :math:`\ddot y = (\kappa\eta (r - y) - \dot y) / T`. Exact ZOH discretisation at ``dt`` via
    the augmented matrix exponential :math:`\exp([[A, B], [0, 0]]\,dt)`.

    Parameters
    ----------
    kappa_eta : float
        Loop gain κη [1/s] (> 0).
    T : float
        Driving-torque time constant [s] (> 0).
    dt : float
        Sample time [s]; 0.02 s is the paper's 50 Hz outer loop.
    label : str
        Label stored on the system.
    """
    if kappa_eta <= 0 or T <= 0:
        raise ValueError(f"kappa_eta and T must be > 0, got kappa_eta={kappa_eta}, T={T}")
    Ac = np.array([[0.0, 1.0], [-kappa_eta / T, -1.0 / T]])
    Bc = np.array([[0.0], [kappa_eta / T]])
    aug = np.zeros((3, 3))
    aug[:2, :2] = Ac
    aug[:2, 2:] = Bc
    E = expm(aug * dt)
    return DiscreteSISO(E[:2, :2], E[:2, 2:], np.array([[1.0, 0.0]]), 0.0, dt, label)


def markov_parameters(sys: DiscreteSISO, n: int, shift: int = 1) -> FloatArray:
    """First column of the lifted matrix, length ``n``.

    ``shift=1``: :math:`h_i = C A^i B` (requires ``D == 0``). ``shift=0``: :math:`h_0 = D`,
    :math:`h_i = C A^{i-1} B`.
    """
    if n < 1:
        raise ValueError(f"horizon n must be >= 1, got {n}")
    if shift not in (0, 1):
        raise ValueError(f"shift must be 0 or 1, got {shift}")
    if shift == 1 and sys.D != 0.0:
        raise ValueError(
            f"system {sys.label!r} has feedthrough D={sys.D}; the one-sample-shift lifting "
            "(diagonal CB) needs D = 0; use shift=0"
        )
    h = np.empty(n)
    start = 0
    if shift == 0:
        h[0] = sys.D
        start = 1
    v = sys.B[:, 0].copy()
    c = sys.C[0]
    for i in range(start, n):
        h[i] = c @ v
        v = sys.A @ v
    # Long horizons of a stable plant decay into subnormal numbers (below 2.2e-308), which make
    # dense BLAS kernels many times slower; they are below any meaningful precision, so flush them.
    h[np.abs(h) < np.finfo(float).tiny] = 0.0
    return h


def lifted_matrix(sys: DiscreteSISO, n: int, shift: int = 1) -> FloatArray:
    r"""Lower-triangular Toeplitz lifted matrix :math:`P \in \mathbb{R}^{n \times n}`.

    :math:`P_{ij} = h_{i-j}` for :math:`i \ge j` with ``h = markov_parameters(sys, n, shift)``.
    """
    h = markov_parameters(sys, n, shift)
    return np.asarray(toeplitz(h, np.zeros(n)), dtype=float)


def free_response(sys: DiscreteSISO, x0: npt.ArrayLike, n: int, shift: int = 1) -> FloatArray:
    r"""Lifted response to the initial state, :math:`C A^{i+\mathrm{shift}} x_0`, ``i < n``."""
    x = np.asarray(x0, dtype=float).reshape(-1)
    if x.shape != (sys.order,):
        raise ValueError(f"x0 must have length {sys.order}, got {x.shape}")
    out = np.empty(n)
    if shift == 1:
        x = sys.A @ x
    for i in range(n):
        out[i] = sys.C[0] @ x
        x = sys.A @ x
    return out


def _samples(x: npt.ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D sample sequence, got shape {arr.shape}")
    return arr


def output_window(y: npt.ArrayLike, n: int, shift: int = 1) -> FloatArray:
    """Lifted output ``[y_shift, ..., y_{shift+n-1}]`` of a measured sequence starting at k = 0.

    With the default ``shift=1`` the sequence must hold at least ``n + 1`` samples
    ``y_0 .. y_n``; ``y_0`` is dropped because no input of the trial acts on it.
    """
    arr = _samples(y, "y")
    if arr.size < n + shift:
        raise ValueError(
            f"need {n + shift} output samples y_0..y_{n + shift - 1} for a horizon of {n} "
            f"with shift {shift}, got {arr.size}"
        )
    return arr[shift : shift + n].copy()


def input_window(u: npt.ArrayLike, n: int) -> FloatArray:
    """Lifted input ``[u_0, ..., u_{n-1}]`` (inputs are never shifted)."""
    arr = _samples(u, "u")
    if arr.size < n:
        raise ValueError(f"need {n} input samples, got {arr.size}")
    return arr[:n].copy()


def to_samples(u_hat: npt.ArrayLike, length: int) -> FloatArray:
    """Sample sequence of ``length`` >= n applying a lifted input; the last value is held."""
    arr = _samples(u_hat, "u_hat")
    if length < arr.size:
        raise ValueError(f"length {length} shorter than the lifted input ({arr.size})")
    out = np.empty(length)
    out[: arr.size] = arr
    out[arr.size :] = arr[-1]
    return out


def serial_disturbance(
    P: FloatArray, r: npt.ArrayLike, free: npt.ArrayLike | None = None
) -> FloatArray:
    r"""Serial-loop repetitive disturbance :math:`\hat d = P [r_0..r_{N-1}] + \text{free}`."""
    n = P.shape[0]
    d = P @ input_window(r, n)
    if free is not None:
        d = d + _samples(free, "free")
    return np.asarray(d, dtype=float)


def interleave_permutation(n: int, n_axes: int = 2) -> IntArray:
    r"""Index array ``p`` with ``v_interleaved = v_blocked[p]``.

    ``v_blocked = [a_0..a_{n-1}, b_0..b_{n-1}]`` and ``v_interleaved = [a_0, b_0, a_1, b_1, ...]``;
    as a matrix, :math:`\Pi = I[p]`, so :math:`P_{\mathrm{int}} = \Pi\,P_{\mathrm{blk}}\,\Pi^T`
    is ``P_blk[np.ix_(p, p)]``.
    """
    return np.arange(n * n_axes).reshape(n_axes, n).T.reshape(-1)


def interleave(axes: Sequence[npt.ArrayLike]) -> FloatArray:
    """Interleave per-axis lifted vectors ``[a, b]`` into ``[a_0, b_0, a_1, b_1, ...]``."""
    stacked = np.stack([_samples(a, "axis vector") for a in axes])
    return np.asarray(stacked.T.reshape(-1), dtype=float)


def deinterleave(v: npt.ArrayLike, n_axes: int = 2) -> list[FloatArray]:
    """Inverse of :func:`interleave`."""
    arr = _samples(v, "v")
    if arr.size % n_axes:
        raise ValueError(f"length {arr.size} is not a multiple of n_axes={n_axes}")
    return [arr[i::n_axes].copy() for i in range(n_axes)]


def block_diagonal(mats: Sequence[FloatArray]) -> FloatArray:
    r"""Block-diagonal per-axis form :math:`\mathrm{blkdiag}(P_\alpha, P_\beta)`."""
    n = sum(m.shape[0] for m in mats)
    out = np.zeros((n, n))
    i = 0
    for m in mats:
        k = m.shape[0]
        out[i : i + k, i : i + k] = m
        i += k
    return out


def interleaved_lifted(systems: Sequence[DiscreteSISO], n: int, shift: int = 1) -> FloatArray:
    r"""Paper's interleaved :math:`(n_{\mathrm{axes}} N) \times (n_{\mathrm{axes}} N)` matrix.

    Built directly from the block-diagonal MIMO system :math:`A = \mathrm{blkdiag}(A_i)` etc.:
    block :math:`(i, j)` is the :math:`n_{\mathrm{axes}}\times n_{\mathrm{axes}}` Markov parameter
    :math:`C A^{i-j} B` (diagonal, since the axes are decoupled).
    """
    k = len(systems)
    h = np.stack([markov_parameters(s, n, shift) for s in systems])  # (k, n)
    out = np.zeros((k * n, k * n))
    for i in range(n):
        for j in range(i + 1):
            block = out[i * k : (i + 1) * k, j * k : (j + 1) * k]
            block[np.diag_indices(k)] = h[:, i - j]
    return out


def toeplitz_matvec(h: FloatArray, x: FloatArray) -> FloatArray:
    """:math:`P x` for lower-triangular Toeplitz ``P`` with first column ``h``, by FFT.

    Linear convolution truncated to ``n`` samples; O(n log n) instead of O(n²).
    """
    n = h.size
    m = 1 << int(np.ceil(np.log2(2 * n - 1))) if n > 1 else 1
    y = np.fft.irfft(np.fft.rfft(h, m) * np.fft.rfft(x, m), m)[:n]
    return np.asarray(y, dtype=float)


def toeplitz_rmatvec(h: FloatArray, x: FloatArray) -> FloatArray:
    """:math:`P^T x` for lower-triangular Toeplitz ``P`` with first column ``h``, by FFT."""
    return toeplitz_matvec(h, x[::-1])[::-1].copy()


def settling_samples(h: npt.ArrayLike, tol: float = 0.01) -> int:
    r"""Samples after an input step until the step response stays within ``tol`` of its end.

    With the Markov parameters :math:`h_i` (first column of the lifted matrix), the step
    response is :math:`s_k = \sum_{i \le k} h_i`; the result is the smallest :math:`K` with
    :math:`|s_k - s_{N-1}| \le \mathrm{tol}\,|s_{N-1}|` for every :math:`k \ge K - 1`, i.e. how
    long a disturbance of the loop lasts [samples] (``tol`` = 0.01: the 1 % settling time).
    """
    s = np.cumsum(_samples(h, "h"))
    if s.size == 0:
        raise ValueError("h must hold at least one Markov parameter")
    if not (0.0 < tol < 1.0):
        raise ValueError(f"tol must lie in (0, 1), got {tol!r}")
    outside = np.nonzero(np.abs(s - s[-1]) > tol * abs(s[-1]))[0]
    return int(outside[-1]) + 2 if outside.size else 1
