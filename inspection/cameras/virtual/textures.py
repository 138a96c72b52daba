"""Reflectance textures of scene surfaces: printed chessboards, playing cards, text, paper.

Every texture is a float32 reflectance image in [0, 1] sampled every ``texel_mm`` over the
surface (row 0 at the surface's top edge), generated from a seed so a scene is the same object
every time it is built. :class:`Texture` also keeps prefiltered copies for anti-aliased lookup.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from inspection.errors import CameraError


@dataclass
class Texture:
    """A reflectance image and its sampling, with a cache of prefiltered versions."""

    image: np.ndarray  # (rows, cols) float32 reflectance
    texel_mm: float
    _filtered: dict[float, np.ndarray] = field(default_factory=dict, repr=False)

    def prefiltered(self, footprint_mm: float) -> np.ndarray:
        """The image low-passed for a pixel footprint (mm on the surface), to avoid aliasing.

        A pixel integrates a ``footprint`` square; a Gaussian of σ ≈ 0.4 footprint stands in for
        that box (slightly wider, to suppress moiré). σ is rounded to 1/4 texel and cached.
        """
        sigma = 0.4 * footprint_mm / self.texel_mm
        key = round(sigma * 4.0) / 4.0
        if key < 0.5:
            return self.image
        if key not in self._filtered:
            if len(self._filtered) > 8:
                self._filtered.clear()
            self._filtered[key] = cv2.GaussianBlur(self.image, (0, 0), key)
        return self._filtered[key]


def _grain(shape: tuple[int, int], *, correlation_texels: float,
           rng: np.random.Generator) -> np.ndarray:
    """Zero-mean, unit-RMS smooth random field with the given correlation length (texels)."""
    rows, cols = shape
    step = max(1.0, correlation_texels / 2.0)
    small = (max(2, int(rows / step) + 2), max(2, int(cols / step) + 2))
    noise = rng.standard_normal(small).astype(np.float32)
    noise = cv2.GaussianBlur(noise, (0, 0), 0.8)
    field_ = cv2.resize(noise, (cols, rows), interpolation=cv2.INTER_CUBIC)
    field_ -= field_.mean()
    return field_ / max(float(field_.std()), 1e-6)


def _canvas(size_mm: tuple[float, float], texel_mm: float) -> tuple[int, int]:
    cols = max(2, int(round(size_mm[0] / texel_mm)))
    rows = max(2, int(round(size_mm[1] / texel_mm)))
    if rows * cols > 24e6:
        raise CameraError(
            f"texture of {size_mm[0]}×{size_mm[1]} mm at {texel_mm} mm/texel needs "
            f"{rows * cols / 1e6:.0f} Mtexels (limit 24); raise texel_mm"
        )
    return rows, cols


def paper(size_mm: tuple[float, float], *, texel_mm: float, rng: np.random.Generator,
          albedo: float = 0.85, grain: float = 0.01, grain_mm: float = 0.15) -> np.ndarray:
    """Plain paper or plaster: uniform ``albedo`` with a faint grain (relative RMS ``grain``)."""
    rows, cols = _canvas(size_mm, texel_mm)
    img = np.full((rows, cols), albedo, np.float32)
    if grain > 0:
        img *= 1.0 + grain * _grain((rows, cols), correlation_texels=grain_mm / texel_mm, rng=rng)
    return np.clip(img, 0.0, 1.0)


def noise(size_mm: tuple[float, float], *, texel_mm: float, rng: np.random.Generator,
          albedo: float = 0.5, contrast: float = 0.25, scale_mm: float = 1.0) -> np.ndarray:
    """A richly textured surface (wood, fabric, cork): two octaves of random blotches."""
    rows, cols = _canvas(size_mm, texel_mm)
    coarse = _grain((rows, cols), correlation_texels=scale_mm / texel_mm, rng=rng)
    fine = _grain((rows, cols), correlation_texels=0.25 * scale_mm / texel_mm, rng=rng)
    img = albedo * (1.0 + contrast * (0.8 * coarse + 0.6 * fine))
    return np.clip(img, 0.0, 1.0).astype(np.float32)


def natural(size_mm: tuple[float, float], *, texel_mm: float, rng: np.random.Generator,
            albedo: float = 0.5, contrast: float = 0.3, finest_mm: float = 0.1,
            octaves: int = 7) -> np.ndarray:
    """A print with the statistics of natural images: amplitude falling as 1/frequency.

    Not a photograph: a sum of ``octaves`` random fields of equal RMS whose correlation lengths
    double from ``finest_mm`` (equal power in every octave is an amplitude spectrum falling as
    1/f, the scale invariance of natural scenes), then ``albedo · (1 + contrast · field)``
    with the field at unit RMS. Unlike a chessboard it has no dominant period, and unlike
    ``noise`` no dominant scale.
    """
    rows, cols = _canvas(size_mm, texel_mm)
    field_ = np.zeros((rows, cols), np.float32)
    for k in range(octaves):
        scale = finest_mm * 2.0 ** k
        field_ += _grain((rows, cols), correlation_texels=scale / texel_mm, rng=rng)
    field_ -= field_.mean()
    field_ /= max(float(field_.std()), 1e-6)
    return np.clip(albedo * (1.0 + contrast * field_), 0.0, 1.0).astype(np.float32)


def chessboard(*, cols: int, rows: int, square_mm: float, margin_mm: float, texel_mm: float,
               rng: np.random.Generator, dark: float = 0.06, light: float = 0.85,
               speckle: float = 0.0, speckle_mm: float = 0.2,
               grain: float = 0.01) -> tuple[np.ndarray, tuple[float, float]]:
    """A printed chessboard of ``cols × rows`` squares with a white margin.

    ``speckle`` adds a printed random pattern (relative RMS) of correlation length
    ``speckle_mm`` over the light squares and the margin, as on a stereo resolution target.
    Returns the image and the board's size in mm. Square edges are drawn exactly (area
    coverage of each texel), so corners stay at their true positions after filtering.
    """
    width = cols * square_mm + 2 * margin_mm
    height = rows * square_mm + 2 * margin_mm
    n_rows, n_cols = _canvas((width, height), texel_mm)
    # texel-centre coordinates relative to the first square's corner, in squares
    xs = ((np.arange(n_cols) + 0.5) * texel_mm - margin_mm) / square_mm
    ys = ((np.arange(n_rows) + 0.5) * texel_mm - margin_mm) / square_mm

    def coverage(s: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        # fraction of each texel lying in even/odd squares along one axis (box-filtered edges)
        half = 0.5 * texel_mm / square_mm
        lo, hi = s - half, s + half

        def cum_odd(t: np.ndarray) -> np.ndarray:
            t = np.clip(t, 0.0, float(n))
            k = np.floor(t)
            return (k // 2) + np.where(k % 2 == 1, t - k, 0.0)

        def cum_in(t: np.ndarray) -> np.ndarray:
            return np.clip(t, 0.0, float(n))

        odd = (cum_odd(hi) - cum_odd(lo)) / (hi - lo)
        inside = (cum_in(hi) - cum_in(lo)) / (hi - lo)
        return inside - odd, odd  # even fraction, odd fraction

    ex, ox = coverage(xs, cols)
    ey, oy = coverage(ys, rows)
    # a square (i, j) is dark when i + j is even; fraction of each texel that is dark
    dark_frac = (np.outer(ey, ex) + np.outer(oy, ox)).astype(np.float32)
    img = np.full((n_rows, n_cols), light, np.float32)
    if speckle > 0:
        img *= 1.0 + speckle * _grain((n_rows, n_cols), correlation_texels=speckle_mm / texel_mm,
                                      rng=rng)
    if grain > 0:
        img *= 1.0 + grain * _grain((n_rows, n_cols), correlation_texels=0.1 / texel_mm, rng=rng)
    img = img * (1.0 - dark_frac) + np.float32(dark) * dark_frac
    return np.clip(img, 0.0, 1.0), (width, height)


def charuco(*, cols: int, rows: int, square_mm: float, marker_mm: float, margin_mm: float,
            texel_mm: float, rng: np.random.Generator, dictionary: str = "DICT_5X5_100",
            dark: float = 0.06, light: float = 0.85,
            grain: float = 0.01) -> tuple[np.ndarray, tuple[float, float]]:
    """A printed ChArUco board of ``cols × rows`` squares (OpenCV's layout) with a white margin.

    Drawn by ``cv2.aruco.CharucoBoard.generateImage`` at a whole number of texels per square
    (``square_mm`` must be a multiple of ``texel_mm``), so square edges fall on texel edges and
    the chessboard corners lie exactly where the board's object points say. Returns the image
    and the board's size in mm.
    """
    per_square = square_mm / texel_mm
    if abs(per_square - round(per_square)) > 1e-6 or abs(margin_mm / texel_mm
                                                         - round(margin_mm / texel_mm)) > 1e-6:
        raise CameraError(f"charuco: square_mm {square_mm} and margin_mm {margin_mm} must be "
                          f"multiples of texel_mm {texel_mm}")
    if not hasattr(cv2.aruco, dictionary):
        raise CameraError(f"charuco: unknown ArUco dictionary {dictionary!r}")
    board = cv2.aruco.CharucoBoard((int(cols), int(rows)), float(square_mm), float(marker_mm),
                                   cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco,
                                                                             dictionary)))
    n = int(round(per_square))
    printed = board.generateImage((int(cols) * n, int(rows) * n), marginSize=0, borderBits=1)
    m = int(round(margin_mm / texel_mm))
    printed = cv2.copyMakeBorder(printed, m, m, m, m, cv2.BORDER_CONSTANT, value=255)
    ink = 1.0 - printed.astype(np.float32) / 255.0
    img = np.full(printed.shape, light, np.float32)
    if grain > 0:
        img *= 1.0 + grain * _grain(img.shape, correlation_texels=0.1 / texel_mm, rng=rng)
    img = img * (1.0 - ink) + np.float32(dark) * ink
    width = cols * square_mm + 2 * margin_mm
    height = rows * square_mm + 2 * margin_mm
    return np.clip(img, 0.0, 1.0), (width, height)


def _spade(mask: np.ndarray, centre: tuple[float, float], size: float, *,
           flip: bool = False) -> None:
    """Draw a spade pip (two lobes, a point, a stem) of height ``size`` texels into ``mask``."""
    cx, cy = centre
    s = size / 2.0
    sign = -1.0 if flip else 1.0
    shift = 4  # sub-texel precision for OpenCV drawing
    sc = 1 << shift

    def p(x: float, y: float) -> tuple[int, int]:
        return int(round((cx + x * s) * sc)), int(round((cy + sign * y * s) * sc))

    r = int(round(0.42 * s * sc))
    for lobe in (-0.42, 0.42):
        cv2.circle(mask, p(lobe, 0.22), r, 255, -1, cv2.LINE_AA, shift)
    top = np.array([p(0.0, -1.0), p(-0.82, 0.12), p(0.82, 0.12)], np.int32)
    cv2.fillPoly(mask, [top], 255, cv2.LINE_AA, shift)
    stem = np.array([p(-0.1, 0.3), p(0.1, 0.3), p(0.35, 1.0), p(-0.35, 1.0)], np.int32)
    cv2.fillPoly(mask, [stem], 255, cv2.LINE_AA, shift)


def _print(img: np.ndarray, mask: np.ndarray, ink: float) -> np.ndarray:
    """Lay ink of reflectance ``ink`` over ``img`` where the uint8 coverage ``mask`` says."""
    cover = mask.astype(np.float32) / 255.0
    return img * (1.0 - cover) + np.float32(ink) * cover


#: pip centres of the number cards in card units (x across 0..1, y down 0..1)
_PIPS: dict[str, list[tuple[float, float]]] = {
    "8": [(0.3, 0.2), (0.7, 0.2), (0.5, 0.35), (0.3, 0.5), (0.7, 0.5), (0.3, 0.8), (0.7, 0.8),
          (0.5, 0.65)],
    "9": [(0.3, 0.2), (0.7, 0.2), (0.3, 0.4), (0.7, 0.4), (0.5, 0.5), (0.3, 0.6), (0.7, 0.6),
          (0.3, 0.8), (0.7, 0.8)],
    "10": [(0.3, 0.2), (0.7, 0.2), (0.5, 0.3), (0.3, 0.4), (0.7, 0.4), (0.3, 0.6), (0.7, 0.6),
           (0.5, 0.7), (0.3, 0.8), (0.7, 0.8)],
}


def _index(mask: np.ndarray, rank: str) -> None:
    """The corner index (rank and a small spade) at the top-left of a card's ``mask``."""
    rows, cols = mask.shape
    cv2.putText(mask, rank, (int(0.04 * cols), int(0.11 * rows)), cv2.FONT_HERSHEY_DUPLEX,
                cols / 420.0, 255, max(2, cols // 160), cv2.LINE_AA)
    _spade(mask, (0.09 * cols, 0.17 * rows), 0.08 * cols)


def playing_card(rank: str, *, size_mm: tuple[float, float], texel_mm: float,
                 rng: np.random.Generator) -> np.ndarray:
    """A spade playing card of the given rank (``8``, ``9``, ``10``, ``J``, ``Q``, ``K``)."""
    if rank not in ("8", "9", "10", "J", "Q", "K"):
        raise CameraError(f"card rank must be one of 8, 9, 10, J, Q, K; got {rank!r}")
    img = paper(size_mm, texel_mm=texel_mm, rng=rng, albedo=0.88, grain=0.012, grain_mm=0.2)
    rows, cols = img.shape
    ink = 0.05
    mask = np.zeros((rows, cols), np.uint8)
    if rank in _PIPS:
        for x, y in _PIPS[rank]:
            _spade(mask, (x * cols, y * rows), 0.17 * cols, flip=y > 0.55)
    else:
        # court card: a framed panel with a patterned figure, as printed cards have
        x0, y0, x1, y1 = int(0.2 * cols), int(0.15 * rows), int(0.8 * cols), int(0.85 * rows)
        figure = noise(((x1 - x0) * texel_mm, (y1 - y0) * texel_mm), texel_mm=texel_mm,
                       rng=rng, albedo=0.45, contrast=0.6, scale_mm=1.5)
        fh, fw = min(figure.shape[0], y1 - y0), min(figure.shape[1], x1 - x0)
        img[y0:y0 + fh, x0:x0 + fw] = figure[:fh, :fw]
        cv2.rectangle(mask, (x0, y0), (x1, y1), 255, max(2, cols // 120), cv2.LINE_AA)
        _spade(mask, (0.5 * cols, 0.55 * rows), 0.22 * cols)
        cv2.putText(mask, rank, (int(0.40 * cols), int(0.38 * rows)), cv2.FONT_HERSHEY_DUPLEX,
                    cols / 180.0, 255, max(2, cols // 90), cv2.LINE_AA)
    _index(mask, rank)
    turned = mask[::-1, ::-1].copy()  # the index is printed again, upside down, at the corner
    _index(turned, rank)
    mask = np.maximum(mask, turned[::-1, ::-1])
    return np.clip(_print(img, mask, ink), 0.0, 1.0)


def printed_text(text: str, *, size_mm: tuple[float, float], texel_mm: float,
                 rng: np.random.Generator, albedo: float = 0.88, ink: float = 0.06,
                 height_frac: float = 0.45) -> np.ndarray:
    """Plain paper with ``text`` printed large in the middle (little texture elsewhere)."""
    if not text:
        raise CameraError("printed text must not be empty")
    img = paper(size_mm, texel_mm=texel_mm, rng=rng, albedo=albedo, grain=0.006, grain_mm=0.3)
    rows, cols = img.shape
    font = cv2.FONT_HERSHEY_DUPLEX
    (tw, th), _ = cv2.getTextSize(text, font, 1.0, 1)
    scale = min(height_frac * rows / th, 0.85 * cols / tw)
    thick = max(2, int(scale * 2.2))
    (tw, th), _ = cv2.getTextSize(text, font, scale, thick)
    mask = np.zeros((rows, cols), np.uint8)
    cv2.putText(mask, text, (int((cols - tw) / 2), int((rows + th) / 2)), font, scale, 255,
                thick, cv2.LINE_AA)
    return np.clip(_print(img, mask, ink), 0.0, 1.0)
