"""Fonts for text the report's base fonts (Helvetica, Courier) have no glyphs for.

Helvetica covers Latin-1 (WinAnsi) only, so a run named in Chinese, Japanese, Greek or with an
emoji would print as ■. :func:`markup` wraps every run of such characters in a
``<font name=...>`` tag naming an embedded TrueType font that has them, found on the machine
(no download): DejaVu Sans (Latin, Greek, Cyrillic, symbols), Droid Sans Fallback (CJK) and
Symbola (emoji, as outlines). ``scripts/setup`` installs them (Debian ``fonts-dejavu-core``,
``fonts-droid-fallback``, ``fonts-symbola``); fonts are registered only when a text needs them.
Characters no font has stay as they are and are counted in :data:`MISSING`.
"""

from __future__ import annotations

import logging
import os
from functools import cache
from pathlib import Path

log = logging.getLogger(__name__)

#: (reportlab font name, candidate files) in the order they are tried
FALLBACKS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("OCFN-DejaVuSans", ("dejavu/DejaVuSans.ttf", "DejaVuSans.ttf")),
    ("OCFN-CJK", ("droid/DroidSansFallbackFull.ttf", "DroidSansFallbackFull.ttf",
                  "wqy/wqy-zenhei.ttc")),
    ("OCFN-Symbols", ("ancient-scripts/Symbola_hint.ttf", "Symbola_hint.ttf", "Symbola.ttf")),
)
#: folders searched for the files above (``OCFN_FONT_DIR`` first, when set)
FONT_DIRS = ("/usr/share/fonts/truetype", "/usr/local/share/fonts", "/usr/share/fonts")

#: characters that no available font could draw (kept for the report's notes)
MISSING: set[str] = set()


def _base_covers(char: str) -> bool:
    """Whether Helvetica/Courier (WinAnsi encoding) can draw ``char``."""
    if char in "\n\t":
        return True
    try:
        char.encode("cp1252")
    except UnicodeEncodeError:
        return False
    return True


def _find(candidates: tuple[str, ...]) -> Path | None:
    dirs = [os.environ["OCFN_FONT_DIR"]] if os.environ.get("OCFN_FONT_DIR") else []
    for folder in [*dirs, *FONT_DIRS]:
        for name in candidates:
            path = Path(folder) / name
            if path.is_file():
                return path
    return None


@cache
def _fonts() -> tuple[tuple[str, frozenset[int]], ...]:
    """Register the fallback fonts found; returns (name, code points covered) for each."""
    from reportlab.pdfbase import pdfmetrics
    from reportlab.pdfbase.ttfonts import TTFError, TTFont

    found = []
    for name, candidates in FALLBACKS:
        path = _find(candidates)
        if path is None:
            log.debug("fallback font %s: none of %s found", name, ", ".join(candidates))
            continue
        try:
            font = TTFont(name, str(path), subfontIndex=0) if path.suffix == ".ttc" \
                else TTFont(name, str(path))
        except (TTFError, OSError) as exc:
            log.warning("fallback font %s at %s not usable: %s", name, path, exc)
            continue
        pdfmetrics.registerFont(font)
        log.debug("fallback font %s: %s", name, path)
        found.append((name, frozenset(font.face.charToGlyph)))
    return tuple(found)


def font_for(char: str) -> str | None:
    """The fallback font that draws ``char`` (``None``: the base font does, or none can)."""
    if _base_covers(char):
        return None
    for name, covered in _fonts():
        if ord(char) in covered:
            return name
    MISSING.add(char)
    return None


def runs(text: str) -> list[tuple[str | None, str]]:
    """Split ``text`` into ``(font or None, piece)`` runs."""
    out: list[tuple[str | None, str]] = []
    for char in text:
        font = font_for(char)
        if out and out[-1][0] == font:
            out[-1] = (font, out[-1][1] + char)
        else:
            out.append((font, char))
    return out


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def markup(text: str) -> str:
    """``text`` escaped for a reportlab paragraph, foreign runs wrapped in ``<font>`` tags."""
    if all(_base_covers(c) for c in text):
        return _escape(text)
    return "".join(_escape(piece) if font is None else f'<font name="{font}">{_escape(piece)}'
                   f"</font>" for font, piece in runs(text))


def draw_string(canvas, x: float, y: float, text: str, *, font: str, size: float,
                align: str = "left") -> None:
    """``canvas.drawString`` with the fallback fonts for what ``font`` cannot draw."""
    from reportlab.pdfbase.pdfmetrics import stringWidth

    pieces = [(f or font, piece) for f, piece in runs(text)]
    width = sum(stringWidth(piece, f, size) for f, piece in pieces)
    if align == "right":
        x -= width
    elif align == "centre":
        x -= width / 2
    for f, piece in pieces:
        canvas.setFont(f, size)
        canvas.drawString(x, y, piece)
        x += stringWidth(piece, f, size)
    canvas.setFont(font, size)


__all__ = ["FALLBACKS", "MISSING", "draw_string", "font_for", "markup", "runs"]
