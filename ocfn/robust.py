"""Huber-weighted iteratively reweighted least squares (IRLS), for any linear model.

Each round: the residuals of the current fit, their robust scale ``1.4826 × MAD`` (the median
absolute deviation; about the residuals' median or about zero, the caller's choice), Huber
weights ``min(1, k·scale / |r|)``, and a weighted refit. It stops when the scale is zero (an
exact fit), after ``iterations`` rounds, or once no coefficient moves by more than
``atol + rtol·max(|old|, floor)``. ``k = 1.345`` gives 95 % efficiency under Gaussian noise.

The model is the caller's: :func:`huber_irls` takes a weighted solver and a residual function,
so the plane fits of :mod:`ocfn.planes` and the scale fit of :mod:`ocfn.fusion` share this loop
while each keeps its own solver, centring and constants.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["HUBER_K", "huber_irls", "huber_weights", "mad_scale"]

#: Huber's tuning constant for 95 % efficiency under Gaussian noise
HUBER_K = 1.345
#: the MAD of a Gaussian times this is its standard deviation
_MAD_TO_SIGMA = 1.4826


def mad_scale(residual: np.ndarray, *, centred: bool) -> float:
    """``1.4826 × median |r - median r|`` (``centred``) or ``1.4826 × median |r|``."""
    if centred:
        return _MAD_TO_SIGMA * float(np.median(np.abs(residual - np.median(residual))))
    return _MAD_TO_SIGMA * float(np.median(np.abs(residual)))


def huber_weights(residual: np.ndarray, threshold: float) -> np.ndarray:
    """Huber's weights ``min(1, threshold / |r|)``: 1 inside the threshold, falling as 1/|r|."""
    return np.minimum(1.0, threshold / np.maximum(np.abs(residual), 1e-300))


def huber_irls(
    solve: Callable[[np.ndarray], np.ndarray],
    residual: Callable[[np.ndarray], np.ndarray],
    start: np.ndarray,
    *,
    iterations: int,
    centred: bool,
    rtol: float,
    atol: float = 0.0,
    floor: float = 0.0,
    k: float = HUBER_K,
    scored: np.ndarray | None = None,
) -> np.ndarray:
    """Huber IRLS from the coefficients ``start`` (e.g. the ordinary least-squares fit).

    Parameters
    ----------
    solve : callable
        ``solve(weights) -> coefficients``: the weighted least-squares fit.
    residual : callable
        ``residual(coefficients) -> r``: the residuals of a fit, one per point.
    start : ndarray
        The first fit's coefficients.
    iterations : int
        Most reweighting rounds.
    centred : bool
        The MAD about the residuals' median (else about zero), see :func:`mad_scale`.
    rtol, atol, floor : float
        Converged once every ``|new - old| <= atol + rtol·max(|old|, floor)``.
    k : float
        Huber's constant, in robust standard deviations.
    scored : ndarray of bool, optional
        The points whose residuals set the robust scale (default: all); every point is
        weighted by it.

    Returns
    -------
    ndarray
        The last fit's coefficients.
    """
    coef = start
    for _ in range(iterations):
        r = residual(coef)
        size = np.abs(r)  # computed once for the scale and the weights
        judged = r if scored is None else r[scored]
        if centred:
            scale = _MAD_TO_SIGMA * float(np.median(np.abs(judged - np.median(judged))))
        else:
            scale = _MAD_TO_SIGMA * float(np.median(size if scored is None else size[scored]))
        if scale <= 0:
            break
        weights = np.minimum(1.0, k * scale / np.maximum(size, 1e-300))  # huber_weights
        previous, coef = coef, solve(weights)
        bound = atol + rtol * np.maximum(np.abs(previous), floor)
        if np.all(np.abs(coef - previous) <= bound):
            break
    return coef
