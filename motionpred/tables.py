"""Markdown tables (readable as plain text too), shared by the command line and the sweep summary."""

from __future__ import annotations

from typing import Iterable, Sequence


def format_table(rows: list[dict], columns: Sequence[str], headers: Sequence[str] | None = None) -> str:
    """A Markdown table of `rows` (dicts) with the given columns; numbers right-aligned."""
    headers = list(headers or columns)
    cells = [[_cell(r.get(c, "")) for c in columns] for r in rows]
    widths = [max([len(h)] + [len(row[i]) for row in cells]) for i, h in enumerate(headers)]

    def line(values):
        return "| " + " | ".join(v.rjust(w) if _is_number(v) else v.ljust(w)
                                 for v, w in zip(values, widths)) + " |"

    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(headers), sep] + [line(row) for row in cells])


def markdown_table(headers: Sequence[str], rows: Iterable[Sequence]) -> str:
    """A plain Markdown table of already formatted cells (no alignment padding)."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _is_number(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False
