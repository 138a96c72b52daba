"""Report tables: a status word is never split across lines."""

from __future__ import annotations

import pytest
from reportlab.lib.units import mm

from reports.pdf import FRAME_W, grid_table


def _lines(cell) -> list[str]:
    """The text of each line a wrapped table cell's Paragraph was broken into."""
    paragraph = cell[0] if isinstance(cell, (list, tuple)) else cell
    lines = []
    for line in paragraph.blPara.lines:
        words = line[1] if isinstance(line, tuple) else [w.text for w in line.words]
        lines.append(" ".join(words))
    return lines


@pytest.mark.parametrize(("widths", "columns"), [
    ([28 * mm, 44 * mm, 42 * mm, 28 * mm, 18 * mm, 18 * mm], 6),  # page 1's criteria table
    (None, 10),  # the card table: ten columns, automatic widths
])
def test_not_conclusive_keeps_its_words_whole(widths, columns):
    status = columns - 1
    rows = [[f"column {i}" for i in range(status)] + ["status"],
            ["0.946 ± 0.044"] * status + ["PASS"],
            ["not measured"] * status + ["NOT CONCLUSIVE"],
            ["not measured"] * status + ["NOT MEASURABLE"]]
    table = grid_table(rows, widths=widths, status_column=status, font_size=8)
    width, _ = table.wrap(FRAME_W, 1000)
    assert width <= FRAME_W + 0.01
    for r, word in ((2, "CONCLUSIVE"), (3, "MEASURABLE")):
        lines = _lines(table._cellvalues[r][status])
        assert any(word in line.split() for line in lines), lines


def test_a_status_column_with_room_keeps_its_widths():
    widths = [28 * mm, 44 * mm, 42 * mm, 28 * mm, 18 * mm, 18 * mm]
    rows = [["criterion", "description", "measured ± U", "limit", "margin", "status"],
            ["slope", "fitted slope", "1.0026 ± 0.0026", "0.98 to 1.02", "0.0174", "PASS"]]
    table = grid_table(rows, widths=widths, status_column=5)
    table.wrap(FRAME_W, 1000)
    assert table._colWidths == pytest.approx(widths)
