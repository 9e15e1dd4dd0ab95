"""The design model of paper Eq. 1: A_M, B_1, C, B_2, K_r, H_1(0) (SPEC §1)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ..config.values import RANGES, as_matrix
from ..errors import DimensionError, SamplingWarning, StabilityError
from ..tolerances import COND_LIMIT, COND_WARN
from ..zoh import zoh_matrices

__all__ = [
    "DesignModel",
    "design_model",
    "model_of",
    "placed_model",
    "baseline_model",
    "integral_model",
    "baseline_gain",
    "lqr_gain",
    "unmatched_basis",
    "check_dc_gain",
]


def unmatched_basis(B_1: np.ndarray) -> np.ndarray:
    """An orthonormal basis of null(B_1^T), signs fixed so each column's largest entry is > 0.

    Parameters
    ----------
    B_1 : (n, m) array

    Returns
    -------
    B_2 : (n, n - m) array with ``B_2.T @ B_1 = 0`` and ``B_2.T @ B_2 = I``.

    Examples
    --------
    >>> import numpy as np
    >>> import l1sym
    >>> B_2 = l1sym.unmatched_basis(np.array([[2000.0], [0.0]]))
    >>> B_2
    array([[0.],
           [1.]])
    """
    import scipy.linalg  # here: 0.25-0.6 s to import, paid only where it computes

    B_2 = scipy.linalg.null_space(B_1.T)
    for j in range(B_2.shape[1]):
        k = np.argmax(np.abs(B_2[:, j]))
        if B_2[k, j] < 0:
            B_2[:, j] = -B_2[:, j]
    return B_2


def baseline_gain(A_p, B_1, poles) -> np.ndarray:
    """Pole-placement baseline ``k_x`` with ``eig(A_p - B_1 k_x) = poles``.

    Uses :func:`scipy.signal.place_poles` (Kautz-Nichols-Van Dooren, robust to
    the conditioning of the eigenvector matrix).

    Parameters
    ----------
    A_p : (n, n) array_like
        The open-loop plant matrix.
    B_1 : (n, m) array_like
        The input matrix.
    poles : (n,) array_like of complex
        The desired closed-loop poles (conjugates both listed).

    Returns
    -------
    k_x : (m, n) array

    Raises
    ------
    DimensionError
        Shapes that do not agree, or the wrong number of poles.
    StabilityError
        A pole in the closed right half plane, or poles that cannot be placed.

    Examples
    --------
    >>> import numpy as np
    >>> import l1sym
    >>> A_p, B_1 = np.array([[0.0, 1.0], [0.0, -0.5]]), np.array([[0.0], [2.0]])
    >>> k_x = l1sym.baseline_gain(A_p, B_1, [-2.0, -3.0])
    >>> np.sort(np.linalg.eigvals(A_p - B_1 @ k_x).real)
    array([-3., -2.])
    """
    A_p = as_matrix(A_p, "A_p")
    n = A_p.shape[0]
    if A_p.shape != (n, n):
        raise DimensionError(f"A_p must be square; got {A_p.shape}")
    B_1 = as_matrix(B_1, "B_1")
    if B_1.shape[0] != n:
        raise DimensionError(f"B_1 must be ({n}, m) to match A_p ({n}, {n}); got {B_1.shape}")
    poles = np.asarray(poles, dtype=complex).reshape(-1)
    if poles.size != n:
        raise DimensionError(f"poles must list {n} poles to match A_p ({n}, {n}); got {poles.size}")
    if np.any(poles.real >= 0) or not np.all(np.isfinite(poles)):
        raise StabilityError(f"poles must all have negative real part; got {poles.tolist()}")
    return _place(A_p, B_1, poles)


def _place(A_p: np.ndarray, B_1: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """:func:`baseline_gain` of checked matrices and poles (a config's)."""
    import scipy.signal  # here, not at import: 0.65 s, and only a baseline placed by l1sym needs it

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = scipy.signal.place_poles(A_p, B_1, poles)
    except ValueError as exc:
        raise StabilityError(f"plant.baseline_poles cannot be placed with (A_p, B_1): {exc}") from None
    k_x = np.real_if_close(result.gain_matrix).real
    with np.errstate(all="ignore"):
        placed = np.linalg.eigvals(A_p - B_1 @ k_x) if np.all(np.isfinite(k_x)) else np.full(len(poles), np.nan)
    worst = placed[np.argmax(np.where(np.isfinite(placed), placed.real, np.inf))]
    if not (np.all(np.isfinite(placed)) and np.all(placed.real < 0)):
        # the gain is computed, but rounding in it moves the poles: the loop l1sym would build is not the one asked
        raise StabilityError(
            f"plant.baseline_poles cannot be placed accurately with (A_p, B_1): scipy's place_poles returned a "
            f"gain (norm {np.linalg.norm(k_x):.3g}) whose closed loop A_p - B_1 k_x has an eigenvalue at "
            f"{worst.real:.6g}{f'{worst.imag:+.3g}j' if worst.imag else ''} instead of the {len(poles)} asked for (placing {len(poles)} poles with "
            f"{B_1.shape[1]} input(s) is ill-conditioned: the gain's rounding moves them); use "
            "plant.baseline_lqr, give plant.k_x, or poles nearer the plant's own"
        )
    if caught:  # scipy's own two-line text says only that its robustness iteration stopped: say what it means
        off = max(float(np.min(np.abs(placed - p))) / max(abs(p), 1.0) for p in poles)
        warnings.warn(
            f"plant.baseline_poles: scipy's place_poles stopped its robustness iteration early "
            f"({result.rtol:.3g} against its default tolerance 0.001; the iteration improves the "
            f"eigenvectors' conditioning, not the poles): the placed poles are within {off:.2g} (relative) of those asked for",
            UserWarning,
            stacklevel=3,
        )
    return k_x


def lqr_gain(A_p, B_1, Q, R, Ts: float | None = None) -> np.ndarray:
    """The LQR baseline ``k_x`` of ``(A_p, B_1)`` with weights ``Q`` (n x n) and ``R`` (m x m).

    Continuous time (``Ts = None``): ``k_x = R^-1 B_1' P`` with ``P`` the stabilising solution of
    ``A_p' P + P A_p - P B_1 R^-1 B_1' P + Q = 0`` (:func:`scipy.linalg.solve_continuous_are`), minimising
    ``integral (x' Q x + u' R u) dt``.  Sampled (``Ts``, the digital baseline): on the ZOH discretisation
    ``(Phi, Gamma)`` of ``(A_p, B_1)`` at ``Ts``, ``k_x = (R + Gamma' P Gamma)^-1 Gamma' P Phi`` with ``P`` the
    stabilising solution of the discrete Riccati equation (:func:`scipy.linalg.solve_discrete_are`),
    minimising ``sum_k (x_k' Q x_k + u_k' R u_k)`` (the weights per sample, not scaled by ``Ts``).

    Raises
    ------
    StabilityError
        ``(A_p, B_1)`` not stabilisable or ``(Q, A_p)`` with an unobservable mode on the imaginary axis (unit
        circle): no stabilising solution.
    """
    import scipy.linalg  # here: 0.25-0.6 s to import, paid only where it computes

    A_p, B_1, Q, R = (np.asarray(M, dtype=float) for M in (A_p, B_1, Q, R))
    where = "continuous" if Ts is None else f"discrete (ZOH at Ts = {Ts:g} s)"
    if Ts is None:
        A, B = A_p, B_1
    else:
        Phi, Gam = zoh_matrices(A_p, Ts)
        A, B = Phi, Gam @ B_1
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # an ill-posed problem is judged by the residual and the poles below
            if Ts is None:
                P = scipy.linalg.solve_continuous_are(A, B, Q, R)
                k_x = np.linalg.solve(R, B.T @ P)
            else:
                P = scipy.linalg.solve_discrete_are(A, B, Q, R)
                k_x = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise StabilityError(
            f"plant.baseline_lqr has no stabilising {where} Riccati solution on (A_p, B_1): {exc} "
            "((A_p, B_1) must be stabilisable and Q must see every mode on the stability boundary)"
        ) from None
    eig = np.linalg.eigvals(A - B @ k_x)
    stable = np.all(eig.real < 0) if Ts is None else np.all(np.abs(eig) < 1.0)
    if not (np.all(np.isfinite(k_x)) and stable):
        raise StabilityError(
            f"plant.baseline_lqr: the {where} Riccati solution does not stabilise (A_p, B_1) (a closed-loop "
            f"eigenvalue at {eig[np.argmax(eig.real if Ts is None else np.abs(eig))]:.6g}): (A_p, B_1) must be "
            "stabilisable and Q must see every mode on the stability boundary"
        )
    return k_x


def check_dc_gain(H1_dc: np.ndarray, where: str = "") -> None:
    """Refuse a DC gain ``H1(0)`` that ``K_r = H1(0)^-1`` cannot be formed from: a condition number beyond
    :data:`~l1sym.tolerances.COND_LIMIT`, or a weakest direction so small that ``K_r`` leaves the plant's range.

    ``where`` prefixes the message (``"at p = 5: "`` for a scheduled design's grid point).

    Raises
    ------
    StabilityError
    """
    cond_H = np.linalg.cond(H1_dc)
    if not np.isfinite(cond_H) or cond_H > COND_LIMIT:
        raise StabilityError(
            f"{where}H1(0) = -C A_m^-1 B_1 must be invertible for K_r = H1(0)^-1; got "
            f"{np.array2string(H1_dc, precision=4)} (condition number {cond_H:.3g})"
        )
    dc_min = float(np.linalg.svd(H1_dc, compute_uv=False).min())
    if dc_min < 1.0 / RANGES["plant"].hi:  # a DC gain near zero: K_r (its inverse) beyond the plant's range
        raise StabilityError(
            f"{where}H1(0) = -C A_m^-1 B_1 has a gain of {dc_min:.3g} in its weakest direction, so K_r = "
            f"H1(0)^-1 reaches {1.0 / dc_min:.3g}, beyond the plant's bound {RANGES['plant'].hi:g}: the output "
            "barely responds to the input at DC; rescale C or check the plant"
        )


@dataclass(frozen=True, kw_only=True)
class DesignModel:
    """The closed loop with its baseline (paper Eq. 1) and what is derived from it.

    Attributes
    ----------
    A_m, B_1, C, B_2 : arrays
        Closed-loop matrix (n x n), matched input (n x m), outputs (m x n),
        unmatched directions (n x (n - m)).
    K_r : (m, m) array
        Feed-forward gain ``H_1(0)^{-1}``.
    H1_dc : (m, m) array
        DC gain ``H_1(0) = -C A_m^{-1} B_1``.
    A_p, k_x : arrays or None
        Open-loop plant and baseline gain when the baseline was designed here.
    B_r : (n, m) array or None
        The reference's own input of an integral baseline (``xi' = r - C x``: ``[0; I]``); ``None`` otherwise.
        With it ``K_r = 0`` (the integrator makes the DC gain from ``r`` to ``y`` the identity) and ``H1(0) = 0``
        (it rejects every constant matched input).
    """

    A_m: np.ndarray
    B_1: np.ndarray
    C: np.ndarray
    B_2: np.ndarray
    K_r: np.ndarray
    H1_dc: np.ndarray
    A_p: np.ndarray | None = None
    k_x: np.ndarray | None = None
    B_r: np.ndarray | None = None

    @property
    def integral(self) -> bool:
        """True for an integral baseline's augmented model (:attr:`B_r` given)."""
        return self.B_r is not None

    @property
    def n(self) -> int:
        """Number of states."""
        return self.A_m.shape[0]

    @property
    def m(self) -> int:
        """Number of inputs (= tracked outputs)."""
        return self.B_1.shape[1]

    @property
    def B(self) -> np.ndarray:
        """``[B_1 B_2]``, square and invertible."""
        return np.hstack([self.B_1, self.B_2])

    @property
    def H2_dc(self) -> np.ndarray:
        """DC gain of the unmatched path ``H_2(0) = -C A_m^{-1} B_2``."""
        return -self.C @ np.linalg.solve(self.A_m, self.B_2)


def design_model(A_m, B_1, C, B_2=None, *, A_p=None, k_x=None) -> DesignModel:
    """Check the design matrices and derive ``B_2``, ``H_1(0)`` and ``K_r``.

    Parameters
    ----------
    A_m : (n, n) array_like
        Hurwitz closed-loop matrix.
    B_1 : (n, m) array_like
        Matched input matrix, ``m <= n``.
    C : (m, n) array_like
        Tracked outputs.
    B_2 : (n, n - m) array_like, optional
        Default :func:`unmatched_basis` of ``B_1``.
    A_p, k_x : array_like, optional
        The open-loop plant and its baseline gain, when ``A_m = A_p - B_1 k_x`` was designed by pole placement.

    Returns
    -------
    DesignModel

    Raises
    ------
    DimensionError
        Shapes that do not agree, or more inputs than states.
    StabilityError
        ``A_m`` not Hurwitz, ``[B_1 B_2]`` or ``H_1(0)`` singular.

    Notes
    -----
    ``H_1(s) = C (sI - A_m)^{-1} B_1``, ``H_1(0) = -C A_m^{-1} B_1``,
    ``K_r = H_1(0)^{-1}`` (paper Eq. 1; seed case ``K_r = 0.025``).

    Examples
    --------
    >>> import l1sym
    >>> model = l1sym.design_model([[-10.0, -50.0], [1.0, 0.0]], [[2000.0], [0.0]], [[0.0, 1.0]])
    >>> model.n, model.m
    (2, 1)
    >>> model.K_r
    array([[0.025]])
    >>> model.B_2.shape
    (2, 1)
    """
    A_m = as_matrix(A_m, "A_m")
    n = A_m.shape[0]
    if A_m.shape != (n, n):
        raise DimensionError(f"A_m must be square; got {A_m.shape}")
    B_1 = as_matrix(B_1, "B_1")
    if B_1.shape[0] != n:
        raise DimensionError(f"B_1 must be ({n}, m) to match A_m ({n}, {n}); got {B_1.shape}")
    m = B_1.shape[1]
    if m > n:
        raise DimensionError(f"B_1 must have at most {n} columns (inputs) for {n} states; got {m}")
    C = as_matrix(C, "C", (m, n))
    if B_2 is not None:
        B_2 = as_matrix(B_2, "B_2")
        if B_2.shape != (n, n - m):
            raise DimensionError(f"B_2 must be ({n}, {n - m}) so that [B_1 B_2] is square; got {B_2.shape}")
    if A_p is not None:
        A_p = as_matrix(A_p, "A_p", (n, n))
    if k_x is not None:
        k_x = as_matrix(k_x, "k_x", (m, n))
    return model_of(A_m, B_1, C, B_2, A_p=A_p, k_x=k_x)


def model_of(A_m, B_1, C, B_2=None, *, A_p=None, k_x=None, B_r=None) -> DesignModel:
    """:func:`design_model` of matrices whose shapes are known to agree (a config's): ``B_2`` defaulted, ``A_m``
    Hurwitz, ``[B_1 B_2]`` and ``H_1(0)`` invertible, ``K_r`` formed (an integral baseline's, ``B_r`` given:
    ``K_r = 0``, and ``-C A_m^-1 B_r`` must be the identity)."""
    n = A_m.shape[0]
    if B_2 is None:
        B_2 = unmatched_basis(B_1)
    eig = np.linalg.eigvals(A_m)
    if np.max(eig.real) >= 0:
        worst = eig[np.argmax(eig.real)]
        raise StabilityError(
            f"A_m must be Hurwitz (all eigenvalues in the open left half plane); got an eigenvalue at {worst:.6g}"
        )
    B = np.hstack([B_1, B_2])
    cond_B = np.linalg.cond(B)
    if not np.isfinite(cond_B) or cond_B > COND_LIMIT:
        raise StabilityError(
            f"[B_1 B_2] must be invertible (full rank {n}); got rank "
            f"{np.linalg.matrix_rank(B)}, condition number {cond_B:.3g}"
        )
    if cond_B > COND_WARN:
        warnings.warn(
            f"[B_1 B_2] is ill-conditioned (condition number {cond_B:.3g}): sigma_hat is sensitive to rounding",
            SamplingWarning,
            stacklevel=2,
        )
    H1_dc = -C @ np.linalg.solve(A_m, B_1)
    if B_r is not None:
        return DesignModel(
            A_m=A_m, B_1=B_1, C=C, B_2=B_2, K_r=np.zeros_like(H1_dc), H1_dc=H1_dc, A_p=A_p, k_x=k_x, B_r=B_r
        )
    check_dc_gain(H1_dc)
    K_r = np.linalg.inv(H1_dc)
    return DesignModel(A_m=A_m, B_1=B_1, C=C, B_2=B_2, K_r=K_r, H1_dc=H1_dc, A_p=A_p, k_x=k_x)


def integral_model(A_p, B_1, C) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The plant augmented with the integrals of the tracking error, ``xi' = r - C x`` (the integrator states
    last): ``(A_pa, B_1a, C_a, B_r)`` with ``A_pa = [[A_p, 0], [-C, 0]]``, ``B_1a = [B_1; 0]``, ``C_a = [C, 0]``,
    ``B_r = [0; I]``."""
    n, m = A_p.shape[0], B_1.shape[1]
    A_pa = np.block([[A_p, np.zeros((n, m))], [-C, np.zeros((m, m))]])
    B_1a = np.vstack([B_1, np.zeros((m, m))])
    C_a = np.hstack([C, np.zeros((m, m))])
    B_r = np.vstack([np.zeros((n, m)), np.eye(m)])
    return A_pa, B_1a, C_a, B_r


def baseline_model(A_p, B_1, C, B_2, plant, Ts: float | None = None, B_r=None) -> DesignModel:
    """The design model of an open-loop plant (matrices whose shapes are known to agree) and the baseline of the
    :class:`~l1sym.config.PlantConfig` ``plant`` (its ``baseline_source``):
    ``k_x`` placed (``baseline_poles``), the LQR gain (``baseline_lqr``: :func:`lqr_gain`, discrete for a digital
    baseline, whose sample time is ``Ts``) or given (``k_x``); ``A_m = A_p - B_1 k_x``.

    Raises
    ------
    StabilityError
        Poles that cannot be placed, an LQR problem with no stabilising solution, a given ``k_x`` that leaves
        ``A_p - B_1 k_x`` with an eigenvalue in the closed right half plane; ``[B_1 B_2]`` or ``H1(0)`` singular.
    """
    source = plant.baseline_source
    if source == "baseline_poles":
        k_x = _place(A_p, B_1, plant.baseline_poles)
    elif source == "baseline_lqr":
        k_x = lqr_gain(A_p, B_1, plant.baseline_lqr.Q, plant.baseline_lqr.R, Ts)
    elif source == "k_x":
        k_x = np.array(plant.k_x, dtype=float)
        eig = np.linalg.eigvals(A_p - B_1 @ k_x)
        if np.max(eig.real) >= 0:
            raise StabilityError(
                f"plant.k_x does not stabilise the plant: A_p - B_1 k_x has an eigenvalue at "
                f"{eig[np.argmax(eig.real)]:.6g} (it must be Hurwitz: it is the design model's A_m)"
            )
    else:
        raise StabilityError("the plant gives no baseline (baseline_poles, baseline_lqr or k_x) on A_p")
    return model_of(A_p - B_1 @ k_x, B_1, C, B_2, A_p=A_p, k_x=k_x, B_r=B_r)


def placed_model(A_p, B_1, C, B_2, poles) -> DesignModel:
    """The design model of an open-loop plant whose shapes are known to agree: ``k_x = place(A_p, B_1, poles)``,
    ``A_m = A_p - B_1 k_x``."""
    k_x = _place(A_p, B_1, poles)
    return model_of(A_p - B_1 @ k_x, B_1, C, B_2, A_p=A_p, k_x=k_x)
