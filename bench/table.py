"""A small table type: what every section returns, printed as markdown and kept in the JSON."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

Cell = Any  # str, int, float or None ("-")


def fmt(v: Cell) -> str:
    """A cell as text: floats to 3 significant digits (no exponent below 1e6), None as "-"."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return f"{v:,}"
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        a = abs(v)
        if a == 0:
            return "0"
        if a >= 1e6:
            return f"{v:,.0f}"
        digits = max(0, 2 - int(math.floor(math.log10(a))))
        return f"{v:,.{digits}f}"
    return str(v)


@dataclass
class Table:
    """A titled table; ``rows`` hold raw values (numbers stay numbers for the JSON)."""

    title: str
    columns: list[str]
    rows: list[list[Cell]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def add(self, *cells: Cell) -> None:
        if len(cells) != len(self.columns):
            raise ValueError(f"{self.title}: a row needs {len(self.columns)} cells, got {len(cells)}")
        self.rows.append(list(cells))

    def column(self, name: str) -> list[Cell]:
        j = self.columns.index(name)
        return [r[j] for r in self.rows]

    def markdown(self) -> str:
        out = [f"### {self.title}", "", "| " + " | ".join(self.columns) + " |",
               "|" + "|".join("---" for _ in self.columns) + "|"]
        out += ["| " + " | ".join(fmt(c) for c in r) + " |" for r in self.rows]
        if self.notes:
            out += [""] + self.notes
        return "\n".join(out) + "\n"

    def to_json(self) -> dict:
        d = asdict(self)
        d["rows"] = [[None if isinstance(c, float) and not math.isfinite(c) else c for c in r]
                     for r in self.rows]
        return d
