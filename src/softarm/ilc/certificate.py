r"""Convergence certificate of a learning law over a set of "true" plants.

For the law :math:`u^{j+1} = Q u^j + L e^j` on a true lifted plant :math:`P_t` with repetitive
disturbance :math:`d` (serial loop: :math:`d = P_t r` plus the free response, see
:func:`softarm.ilc.lifted.serial_disturbance`), the error is :math:`e^j = y_{SP} - P_t u^j - d` and

.. math::

    u^{j+1} = T u^j + L (y_{SP} - d), \qquad T = Q - L P_t .

The iteration converges for every initial correction iff :math:`\rho(T) < 1`; the correction
error :math:`\|u^j - u^*\|_2` decreases monotonically if :math:`\sigma_{\max}(T) < 1`. The fixed
point and the converged error are

.. math::

    u^* = (I - Q + L P_t)^{-1} L (y_{SP} - d), \qquad e^* = y_{SP} - d - P_t u^* ;

with :math:`d = P_t y_{SP}` this is the expression :math:`(I - Q + L P)^{-1} L (I - P) y_{SP}`.
When :math:`P_t` is invertible (:math:`CB \ne 0`) the error obeys
:math:`e^{j+1} - e^* = P_t T P_t^{-1} (e^j - e^*)`, and :math:`\sigma_{\max}(P_t T P_t^{-1}) < 1`
certifies a monotone decrease of :math:`\|e^j - e^*\|_2`; it is reported as
``sigma_max_error``. All quantities are dense O(N³) (N = 139 at 50 Hz is instant).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from softarm.ilc.lifted import DiscreteSISO, lifted_matrix

FloatArray = npt.NDArray[np.float64]


class CertificateError(RuntimeError):
    """Learning was refused because the certificate failed (or is missing)."""


@dataclass(frozen=True)
class PlantCertificate:
    """Certificate of the law on one true plant.

    Attributes
    ----------
    label : str
        Name of the plant (e.g. ``"pbar=1.0bar,m=0.1kg,+10%"``).
    rho : float
        Spectral radius of :math:`Q - L P_t`.
    sigma_max : float
        Largest singular value of :math:`Q - L P_t`.
    sigma_max_error : float
        Largest singular value of the error-domain map :math:`P_t (Q - L P_t) P_t^{-1}`
        (``inf`` when :math:`P_t` is singular).
    u_star, e_star : ndarray or None
        Predicted converged correction and error [rad] for the given reference (None if no
        reference was given or the iteration does not converge).
    """

    label: str
    rho: float
    sigma_max: float
    sigma_max_error: float
    u_star: FloatArray | None = field(default=None, repr=False)
    e_star: FloatArray | None = field(default=None, repr=False)

    @property
    def converges(self) -> bool:
        r""":math:`\rho < 1`."""
        return self.rho < 1.0

    @property
    def monotone(self) -> bool:
        r""":math:`\sigma_{\max} < 1` (monotone decrease of the correction error)."""
        return self.sigma_max < 1.0


@dataclass(frozen=True)
class Certificate:
    """Certificate over a set of plants; ``worst`` is the plant with the largest ρ."""

    plants: tuple[PlantCertificate, ...]

    @property
    def worst(self) -> PlantCertificate:
        """Plant with the largest spectral radius."""
        return max(self.plants, key=lambda p: p.rho)

    @property
    def rho_max(self) -> float:
        """Worst spectral radius."""
        return max(p.rho for p in self.plants)

    @property
    def sigma_max(self) -> float:
        """Worst largest singular value."""
        return max(p.sigma_max for p in self.plants)

    @property
    def converges(self) -> bool:
        """All plants have ρ < 1."""
        return all(p.converges for p in self.plants)

    @property
    def monotone(self) -> bool:
        """All plants have σ_max < 1."""
        return all(p.monotone for p in self.plants)

    def summary(self) -> dict[str, object]:
        """JSON-ready summary (no arrays)."""
        return {
            "converges": self.converges,
            "monotone": self.monotone,
            "rho_max": self.rho_max,
            "sigma_max": self.sigma_max,
            "worst": self.worst.label,
            "plants": [
                {
                    "label": p.label,
                    "rho": p.rho,
                    "sigma_max": p.sigma_max,
                    # inf (singular P_t, e.g. a delayed plant with CB = 0) is not valid JSON
                    "sigma_max_error": (
                        p.sigma_max_error if np.isfinite(p.sigma_max_error) else None
                    ),
                }
                for p in self.plants
            ],
        }

    def require(self, monotone: bool = False) -> None:
        """Raise :class:`CertificateError` unless all plants converge (and, optionally, σ < 1)."""
        bad = [p for p in self.plants if not p.converges or (monotone and not p.monotone)]
        if bad:
            desc = ", ".join(f"{p.label}: rho={p.rho:.4g}, sigma={p.sigma_max:.4g}" for p in bad)
            need = "sigma_max < 1" if monotone else "rho < 1"
            raise CertificateError(f"learning law not certified ({need} fails for {desc})")


def _plant_matrix(plant: DiscreteSISO | npt.ArrayLike, n: int, shift: int) -> FloatArray:
    if isinstance(plant, DiscreteSISO):
        return lifted_matrix(plant, n, shift)
    P = np.asarray(plant, dtype=float)
    if P.shape != (n, n):
        raise ValueError(f"true plant must be a DiscreteSISO or a {n}×{n} matrix, got {P.shape}")
    return P


def certify_plant(
    Q: FloatArray,
    L: FloatArray,
    P_true: FloatArray,
    label: str = "",
    reference: npt.ArrayLike | None = None,
    disturbance: npt.ArrayLike | None = None,
) -> PlantCertificate:
    """Certificate of the law ``(Q, L)`` on one lifted true plant.

    Parameters
    ----------
    Q, L : ndarray, shape (n, n)
        Learning matrices (e.g. :meth:`NormOptimalILC.learning_matrices`).
    P_true : ndarray, shape (n, n)
        True lifted plant.
    label : str
        Plant label.
    reference : array_like, optional
        Lifted reference :math:`y_{SP}` [rad] for the predicted fixed point.
    disturbance : array_like, optional
        Repetitive disturbance :math:`d`; defaults to :math:`P_t y_{SP}` (the paper's serial loop).
    """
    n = Q.shape[0]
    with np.errstate(over="ignore", invalid="ignore"):
        T = Q - L @ P_true
    if not (np.all(np.isfinite(T)) and np.all(np.isfinite(P_true))):
        # an unstable true plant overflows its lifted matrix: certainly not certified
        return PlantCertificate(label, float("inf"), float("inf"), float("inf"), None, None)
    rho = float(np.max(np.abs(np.linalg.eigvals(T))))
    sigma = float(np.linalg.norm(T, 2))
    try:
        E = np.linalg.solve(P_true.T, (P_true @ T).T).T  # P T P⁻¹
        sigma_e = float(np.linalg.norm(E, 2))
    except np.linalg.LinAlgError:
        sigma_e = float("inf")
    u_star = e_star = None
    if reference is not None and rho < 1.0:
        r = np.asarray(reference, dtype=float)
        d = P_true @ r if disturbance is None else np.asarray(disturbance, dtype=float)
        try:
            u_star = np.linalg.solve(np.eye(n) - T, L @ (r - d))
            e_star = r - d - P_true @ u_star
        except np.linalg.LinAlgError:
            u_star = e_star = None
    return PlantCertificate(label, rho, sigma, sigma_e, u_star, e_star)


def certify(
    Q: FloatArray,
    L: FloatArray,
    plants: Mapping[str, DiscreteSISO | npt.ArrayLike] | Iterable[DiscreteSISO],
    reference: npt.ArrayLike | None = None,
    shift: int = 1,
) -> Certificate:
    """Certificate of ``(Q, L)`` over labelled true plants.

    Parameters
    ----------
    Q, L : ndarray, shape (n, n)
        Learning matrices.
    plants : mapping label -> DiscreteSISO or lifted matrix, or iterable of DiscreteSISO
        True plants, e.g. the closed loop over the LPV grid (p̄ range × mass range) and the
        identified model's uncertainty; systems are lifted over n samples with ``shift``.
    reference : array_like, optional
        Lifted reference for the predicted fixed point (serial loop, :math:`d = P_t y_{SP}`).
    shift : int
        Lifting convention for state-space plants (see :mod:`softarm.ilc.lifted`).
    """
    Q = np.asarray(Q, dtype=float)
    L = np.asarray(L, dtype=float)
    n = Q.shape[0]
    if Q.shape != (n, n) or L.shape != (n, n):
        raise ValueError(f"Q and L must be square and equal in size, got {Q.shape}, {L.shape}")
    if isinstance(plants, Mapping):
        items = list(plants.items())
    else:
        items = [(p.label or f"plant{i}", p) for i, p in enumerate(plants)]
    if not items:
        raise ValueError("certify needs at least one true plant")
    certs = tuple(
        certify_plant(Q, L, _plant_matrix(p, n, shift), label, reference) for label, p in items
    )
    return Certificate(certs)
