"""Uncertainty budgets (JCGM 100:2008, "GUM") for every result of a run.

A budget lists the components of one result: each with its standard uncertainty ``u`` (in the
input quantity's unit), its sensitivity coefficient ``c`` (result unit per input unit) and its
contribution ``|c|·u`` (result unit); the combined standard uncertainty ``u_c`` is the root sum
of squares of the contributions (the inputs are taken as uncorrelated, GUM eq. 10) and the
expanded uncertainty is ``U = k·u_c`` with ``k = 2``.

The components and where each comes from:

- **spatially correlated per-pixel noise** (type A): the plane's residuals in the region, their
  standard deviation σ and the effective number of independent samples: the smaller of
  ``N / A`` with ``A`` the correlation area, the sum of the residuals' normalised
  autocorrelation over the lags while it stays positive, and ``σ² / var(mean)`` from the spread
  of block means (a block, or cluster, estimate that also holds for sparse, clustered
  measurements) (:func:`region_noise`); ``u = σ / √n_eff``. Neighbouring pixels'
  errors move together (overlapping matching windows, the prior's smoothing), so ``N`` pixels
  are worth far fewer independent samples.
- **plane-model misfit** (type B): a quadratic surface fitted to the plane's residuals; its value
  ``Δ`` at the region's centre is how far the centre depth depends on the choice of the plane
  model. The noise alone gives ``Δ`` a spread ``s_Δ`` (already counted by the noise line), so
  what is beyond it, ``√max(Δ² − s_Δ², 0)``, is taken as the half-width of a rectangular
  distribution (``/√3``).
- **trimming** (type B): how far the centre depth moves when the outlier threshold of the
  trimmed fit is scaled by 0.75 and 1.5 (rectangular, the largest move as half-width).
- **edge pixels** (type B, found regions): how far the depth moves without the pixels within
  the matching reach of the outline, beyond the noise (``analysis.sensitivity``; rectangular).
- **measurement method** (type B, fused depth only): the fused plane against the stereo plane
  of the same region on the same centre ray (rectangular); without stereo no measurement.
- **repeatability across frames** (type A): the standard deviation ``s`` of a region's depth
  across the F frames of a step over ``√F``. The per-pixel noise line then keeps only its part
  that is the same on every frame, ``√max(u_noise² − s², 0)`` (the frame-to-frame part is in
  ``s``), so the two do not count the sensor noise twice.
- the coverage factor: ``k = t₀.₉₇₅(ν_eff)`` from the Welch–Satterthwaite degrees of freedom
  (GUM G.4) when a type-A component rests on few degrees of freedom (F − 1 for the frames,
  n − 2 for a line's scatter), else 2.
- **calibration** (type B): depth is ``Z = f·B/d`` (rectified focal length ``f`` px, baseline
  ``B`` mm), so ``∂Z/∂B = Z/B`` and ``∂Z/∂f = Z/f``; the standard uncertainties of ``B`` and
  ``f`` are those the calibration file declares in ``metadata.uncertainty`` (k = 1). A
  calibration that declares none gets a visible "not declared" line and a warning.
- **the stage** (type B): encoder quantisation (one count ``q``, ``u = q/√12``) and the actuator's
  specified bidirectional repeatability (a bound ``a``, ``u = a/√3``), for results measured
  against the commanded positions (the sweep's slope).
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np

from runformat import DECISION_RULES
from runformat import finite_or_none as _f

K = 2.0
#: encoder counts per mm of the Z8xx / Z9xx actuators (``stage.units``): one count is 28.94 nm
Z_COUNTS_PER_MM = 34_554.96
#: declared stage specifications by actuator family: the manufacturer's bidirectional
#: repeatability bound (µm) of the Z8 / Z9 DC servo actuators
ACTUATOR_SPECS: dict[str, dict[str, Any]] = {
    "Z9": {"bidirectional_repeatability_um": 1.5, "counts_per_mm": Z_COUNTS_PER_MM,
           "source": "Z9-series DC servo actuator specification: bidirectional repeatability "
                     "< 1.5 µm"},
    "Z8": {"bidirectional_repeatability_um": 1.5, "counts_per_mm": Z_COUNTS_PER_MM,
           "source": "Z8-series DC servo actuator specification: bidirectional repeatability "
                     "< 1.5 µm"},
}
NOT_DECLARED = "calibration uncertainty not declared in the calibration file (metadata.uncertainty)"


# --- components and budgets -----------------------------------------------------------------
def component(name: str, u: float | None, *, unit: str, c: float = 1.0, kind: str = "A",
              note: str = "", dof: int | None = None) -> dict[str, Any]:
    """One line of a budget: ``u`` in ``unit``, sensitivity ``c``, contribution ``|c|·u``.

    ``u`` None marks a component that could not be evaluated (shown, contributes nothing);
    ``dof`` its degrees of freedom (None: many, as for a type-B value or a pooled estimate).
    """
    contribution = None if u is None else abs(float(c)) * float(u)
    return {"name": name, "kind": kind, "u": None if u is None else float(u), "unit": unit,
            "sensitivity": float(c), "contribution": contribution, "dof": dof, "note": note}


def coverage_factor(components: list[dict[str, Any]]) -> tuple[float, float | None]:
    """k for about 95 % coverage and ν_eff (Welch–Satterthwaite, GUM G.4; None: infinite).

    ``k = t(ν_eff)`` at the two-sided 95.45 % level (→ 2 for many degrees of freedom), never
    below 2.
    """
    from scipy import stats

    parts = [c for c in components if c["contribution"]]
    total = sum(c["contribution"] ** 2 for c in parts)
    finite = [c for c in parts if c.get("dof")]
    if not finite or total <= 0:
        return K, None
    nu = total ** 2 / sum(c["contribution"] ** 4 / c["dof"] for c in finite)
    return max(K, float(stats.t.ppf(0.97725, nu))), float(nu)


def combine(quantity: str, value: float | None, unit: str, components: list[dict[str, Any]], *,
            warnings_: list[str] | None = None) -> dict[str, Any]:
    """A budget: the components, ``u_c`` (root sum of squares), ``U = k·u_c`` and the text.

    ``k`` is :func:`coverage_factor`'s (2 unless a type-A component has few degrees of
    freedom); ``nu_eff`` is reported beside it.
    """
    parts = [c["contribution"] for c in components if c["contribution"] is not None]
    u_c = math.sqrt(sum(p * p for p in parts)) if parts else None
    k, nu = coverage_factor(components)
    U = None if u_c is None else k * u_c
    return {"quantity": quantity, "value": _f(value), "unit": unit, "components": components,
            "u_c": u_c, "k": k, "nu_eff": nu, "U": U,
            "text": format_measurement(value, U, unit), "warnings": list(warnings_ or [])}


# --- the noise of a region ------------------------------------------------------------------
def region_noise(residual_um: np.ndarray, *, max_lag_px: int = 64) -> dict[str, Any] | None:
    """Per-pixel noise, correlation area and model misfit of a plane's residual map.

    Parameters
    ----------
    residual_um : ndarray, shape (H, W), µm
        Residuals of a plane fit, NaN where the pixel was not used.
    max_lag_px : int
        Largest lag (px) over which the autocorrelation is summed.

    Returns
    -------
    dict or None
        ``noise_um`` (σ of the residuals, 3 degrees of freedom for the plane removed),
        ``n_px``, ``corr_area_px`` (A: Σ of the normalised autocorrelation, weighted by the
        pairs at each lag, summed ring by ring of lag radius while two neighbouring rings
        add up to more than zero — Geyer's initial positive sequence — at most
        ``max_lag_px``), ``n_eff = n_px / A`` (1 ≤ n_eff ≤ n_px), ``corr_length_px`` (where the
        sum was cut) and ``misfit_um`` (a quadratic surface fitted to the residuals, at their
        centroid). None when fewer than 16 pixels.

    Notes
    -----
    ``var(mean) = σ²/N² · Σ_lag ρ(lag)·M(lag)`` for a stationary field with correlation ρ and
    ``M(lag)`` pixel pairs at each lag, so ``n_eff = N² / Σ ρ·M``. White noise gives A = 1.
    """
    r = np.asarray(residual_um, dtype=np.float64)
    if r.ndim != 2:
        raise ValueError(f"residual_um must be 2-D, got shape {r.shape}")
    mask = np.isfinite(r)
    n = int(mask.sum())
    if n < 16:
        return None
    from ocfn.measure import mask_bbox

    x0, y0, bw, bh = mask_bbox(mask)
    r, mask = r[y0:y0 + bh, x0:x0 + bw], mask[y0:y0 + bh, x0:x0 + bw]
    values = r[mask]
    centred = np.where(mask, r - values.mean(), 0.0)
    sigma = math.sqrt(float(np.sum(centred ** 2)) / max(n - 3, 1))
    h, w = r.shape
    shape = (_fast(2 * h - 1), _fast(2 * w - 1))
    spectrum = np.fft.rfft2(centred, shape)
    cov = np.fft.irfft2(np.abs(spectrum) ** 2, shape)
    pairs = np.fft.irfft2(np.abs(np.fft.rfft2(mask.astype(np.float64), shape)) ** 2, shape)
    L = int(min(max_lag_px, h - 1, w - 1))
    lag_y = np.r_[0:L + 1, -L:0]
    lag_x = np.r_[0:L + 1, -L:0]
    cov = cov[np.ix_(lag_y % shape[0], lag_x % shape[1])]
    pairs = np.rint(pairs[np.ix_(lag_y % shape[0], lag_x % shape[1])])
    var0 = cov[0, 0] / max(pairs[0, 0], 1.0)
    if var0 <= 0:
        return {"noise_um": 0.0, "n_px": n, "corr_area_px": 1.0, "n_eff": float(n),
                "corr_length_px": 0, "misfit_um": 0.0, "misfit_sd_um": 0.0}
    enough = pairs >= 0.1 * n
    rho = np.where(enough, cov / np.maximum(pairs, 1.0) / var0, 0.0)
    radius = np.rint(np.hypot(lag_y[:, None], lag_x[None, :])).astype(int)
    weighted = np.where(enough, rho * pairs / n, 0.0)
    rings = np.bincount(radius.ravel(), weights=weighted.ravel(), minlength=L + 2)[:L + 2]
    # Geyer's initial positive sequence: add rings while two neighbouring rings sum to > 0
    area, cut = float(rings[0]), 1
    while cut + 1 <= L and rings[cut] + rings[cut + 1] > 0.0:
        area += float(rings[cut] + rings[cut + 1])
        cut += 2
    area = min(max(area, 1.0), float(n))
    n_blocks, block_px, n_eff_blocks = _block_n_eff(centred, mask, sigma)
    n_eff = min(n / area, n_eff_blocks) if n_eff_blocks else n / area
    misfit, leverage = _quadratic_misfit(r, mask)
    return {"noise_um": sigma, "n_px": n, "corr_area_px": n / n_eff, "n_eff": n_eff,
            "n_eff_acf": n / area, "n_eff_blocks": n_eff_blocks, "block_px": block_px,
            "corr_length_px": int(cut), "misfit_um": misfit,
            "misfit_sd_um": sigma * math.sqrt(leverage * n / n_eff)}


def _block_n_eff(centred: np.ndarray, mask: np.ndarray, sigma: float, *,
                 min_blocks: int = 16) -> tuple[int, int, float | None]:
    """n_eff from the spread of block means (the cluster, or batch-means, variance).

    The region is cut into square blocks of the largest size (16·2^k px) that still leaves
    ``min_blocks`` occupied blocks; the variance of the region's mean is
    ``B/(B−1)·Σ n_b²·m_b² / N²`` (``m_b`` the centred mean of block b holding ``n_b`` pixels),
    which holds whatever the correlation inside a block (clustered, sparse measurements).
    Returns (blocks, block size px, n_eff = σ² / var) or (0, 0, None) when too few blocks.
    """
    h, w = mask.shape
    best: tuple[int, int, float | None] = (0, 0, None)
    size = 16
    while size <= max(h, w):
        rows, cols = -(-h // size), -(-w // size)
        pad = ((0, rows * size - h), (0, cols * size - w))
        sums = np.pad(centred, pad).reshape(rows, size, cols, size).sum(axis=(1, 3))
        counts = np.pad(mask, pad).reshape(rows, size, cols, size).sum(axis=(1, 3))
        occupied = counts > 0
        blocks = int(occupied.sum())
        if blocks < min_blocks:
            break
        n = float(counts.sum())
        var_mean = blocks / (blocks - 1) * float(np.sum(sums[occupied] ** 2)) / n ** 2
        if var_mean > 0 and sigma > 0:
            best = (blocks, size, min(max(sigma ** 2 / var_mean, 1.0), n))
        size *= 2
    return best


def _quadratic_misfit(r: np.ndarray, mask: np.ndarray) -> tuple[float, float]:
    """Value at the centroid of a quadratic surface least-squares fitted to the residuals.

    Also returns that value's variance per unit noise variance, ``(XᵀX)⁻¹[0, 0]`` (the noise
    alone gives the misfit a spread of ``σ·√(that·N/n_eff)``).
    """
    ys, xs = np.nonzero(mask)
    z = r[mask]
    u, v = xs - xs.mean(), ys - ys.mean()
    scale = max(float(np.abs(u).max()), float(np.abs(v).max()), 1.0)
    u, v = u / scale, v / scale
    design = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        coef, *_ = np.linalg.lstsq(design, z, rcond=None)
        try:
            leverage = float(np.linalg.inv(design.T @ design)[0, 0])
        except np.linalg.LinAlgError:
            leverage = 1.0
    return float(coef[0]), leverage


def _fast(n: int) -> int:
    from scipy.fft import next_fast_len

    return int(next_fast_len(int(n), real=True))


# --- calibration and stage ------------------------------------------------------------------
def calibration_uncertainty(calibration: dict[str, Any] | None) -> dict[str, Any]:
    """The calibration's declared standard uncertainties, relative to its baseline and focal.

    ``calibration`` is the calibration file's JSON object. Returns ``declared`` (bool),
    ``method``, ``baseline_mm`` / ``rectified_focal_px`` (σ, k = 1), ``B_mm`` and ``f_px``
    (the values, the focal from the left camera's fx), ``rel_baseline`` and ``rel_focal``.
    """
    cal = calibration or {}
    meta = cal.get("metadata") or {}
    unc = meta.get("uncertainty") if isinstance(meta, dict) else None
    try:
        B = float(np.linalg.norm(np.asarray(cal.get("T"), dtype=np.float64)))
    except (TypeError, ValueError):
        B = float("nan")
    try:
        f = float((cal.get("left") or {}).get("K")[0][0])
    except (TypeError, ValueError, IndexError, KeyError):
        f = float("nan")
    out: dict[str, Any] = {"declared": False, "method": None, "B_mm": _f(B), "f_px": _f(f)}
    if not isinstance(unc, dict):
        return out
    sb, sf = unc.get("baseline_mm"), unc.get("rectified_focal_px")
    if not all(isinstance(v, int | float) and not isinstance(v, bool) and v >= 0
               for v in (sb, sf)) or not (B > 0 and f > 0):
        return out
    out.update({"declared": True, "method": str(unc.get("method", "")),
                "baseline_mm": float(sb), "rectified_focal_px": float(sf),
                "rel_baseline": float(sb) / B, "rel_focal": float(sf) / f})
    return out


def calibration_components(scale: float, unit: str, cal: dict[str, Any]) -> tuple[list, list]:
    """Components of a result proportional to ``f·B`` (a depth or a displacement).

    ``scale`` is the result's value in ``unit``; the sensitivities are ``scale/B`` and
    ``scale/f``. Returns (components, warnings).
    """
    if not cal.get("declared"):
        return ([component("calibration (baseline, focal length)", None, unit="-", c=0.0,
                           kind="B", note=NOT_DECLARED)], [NOT_DECLARED])
    B, f = cal["B_mm"], cal["f_px"]
    how = f" ({cal['method']})" if cal.get("method") else ""
    return ([component("calibration: baseline B", cal["baseline_mm"], unit="mm",
                       c=scale / B, kind="B", note=f"declared σ_B{how}; ∂/∂B = value/B"),
             component("calibration: rectified focal length f", cal["rectified_focal_px"],
                       unit="px", c=scale / f, kind="B",
                       note=f"declared σ_f{how}; ∂/∂f = value/f")], [])


def stage_spec(actuator: str | None) -> dict[str, Any] | None:
    """The declared specification of an actuator (``ACTUATOR_SPECS`` by family), or None."""
    if not actuator:
        return None
    name = str(actuator).upper()
    for family, spec in ACTUATOR_SPECS.items():
        if name.startswith(family):
            return {"actuator": name, **spec}
    return None


def stage_position_u_um(spec: dict[str, Any]) -> tuple[float, float]:
    """Standard uncertainties of one stage position, µm: (quantisation, repeatability)."""
    q_um = 1000.0 / spec["counts_per_mm"]
    return q_um / math.sqrt(12.0), spec["bidirectional_repeatability_um"] / math.sqrt(3.0)


# --- the value as a metrologist writes it --------------------------------------------------
UNIT_SYMBOLS = {"um": "µm", "mm": "mm", "%": "%", "1": "", "px": "px", "": ""}


def round_measurement(value: float | None, U: float | None) -> tuple[str | None, str | None]:
    """``value`` and ``U`` as text: U to two significant digits, the value to the same place.

    >>> round_measurement(1.00222, 0.00234321)
    ('1.0022', '0.0023')
    >>> round_measurement(219.8312, 0.996)
    ('219.8', '1.0')
    >>> round_measurement(12345.0, 1234.0)
    ('12300', '1200')
    """
    from decimal import ROUND_HALF_UP, Decimal

    if value is None or not math.isfinite(value):
        return None, None
    if U is None or not math.isfinite(U) or U <= 0:
        return f"{value:.4g}", None
    exponent = math.floor(math.log10(U)) - 1  # place of the second significant digit
    u_dec = Decimal(repr(float(U))).quantize(Decimal(1).scaleb(exponent), ROUND_HALF_UP)
    if u_dec >= Decimal(1).scaleb(exponent + 2):  # 0.0996 -> 0.100: one place less
        exponent += 1
        u_dec = Decimal(repr(float(U))).quantize(Decimal(1).scaleb(exponent), ROUND_HALF_UP)
    v_dec = Decimal(repr(float(value))).quantize(Decimal(1).scaleb(exponent), ROUND_HALF_UP)
    places = max(-exponent, 0)
    return f"{v_dec:.{places}f}", f"{u_dec:.{places}f}"


def format_measurement(value: float | None, U: float | None, unit: str = "") -> str:
    """``"1.0022 ± 0.0023"``, ``"219.83 ± 0.25 mm"``, ``"12.0 ± 3.1 µm"`` (unit symbols)."""
    v, u = round_measurement(value, U)
    symbol = UNIT_SYMBOLS.get(unit, unit)
    tail = f" {symbol}" if symbol else ""
    if v is None:
        return "not measured"
    if u is None:
        return f"{v}{tail}"
    return f"{v} ± {u}{tail}"


# --- decisions ------------------------------------------------------------------------------
RULES = DECISION_RULES  # the rules' names and statements belong to the run folder's format
NOT_CONCLUSIVE = "NOT CONCLUSIVE"
NOT_MEASURABLE = "NOT MEASURABLE"


def decide(margin: float, U: float | None, rule: str = "guarded") -> str:
    """PASS / FAIL / NOT CONCLUSIVE from the margin (distance inside the limit) and U.

    >>> decide(0.5, 0.2), decide(-0.5, 0.2), decide(0.1, 0.2), decide(0.1, 0.2, "simple")
    ('PASS', 'FAIL', 'NOT CONCLUSIVE', 'PASS')
    """
    if rule not in RULES:
        raise ValueError(f"decision rule must be one of {sorted(RULES)}, got {rule!r}")
    if rule == "simple" or not U:
        return "PASS" if margin >= 0 else "FAIL"
    if margin > U:
        return "PASS"
    if margin < -U:
        return "FAIL"
    return NOT_CONCLUSIVE



__all__ = ["ACTUATOR_SPECS", "K", "NOT_CONCLUSIVE", "NOT_MEASURABLE", "RULES",
           "calibration_components", "calibration_uncertainty", "combine", "component",
           "coverage_factor", "decide",
           "format_measurement", "region_noise", "round_measurement", "stage_position_u_um",
           "stage_spec"]
