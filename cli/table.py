"""Plain-text tables for the commands' output."""

from __future__ import annotations


def table_row(cells: list[str], widths: list[int]) -> str:
    """The cells right-aligned to ``widths``, two spaces apart."""
    return "  ".join(c.rjust(w) for c, w in zip(cells, widths))
