"""The table model of ``mixdepth-tables``: cells (means of runs), columns, rows, blocks ranked together, tables."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["Cell", "Column", "Row", "Block", "Table"]


@dataclass(frozen=True)
class Cell:
    """The mean of ``count`` runs' values for one table cell."""

    mean: float
    count: int = 1

    def __post_init__(self) -> None:
        if not isinstance(self.count, int) or self.count < 1:
            raise ValueError(f"count must be a positive integer, got {self.count!r}")
        if not math.isfinite(self.mean):
            raise ValueError(f"mean must be finite, got {self.mean!r}")


@dataclass(frozen=True)
class Column:
    """A numeric column: the header text, the direction that is better and the decimals shown.

    ``arrow`` adds the direction arrow to the header (the paper does so for metric columns, not for the training
    data columns of Tables 2 and 3). ``latex_header`` replaces the escaped ``header`` in LaTeX (for mathematics).
    """

    key: str
    header: str
    higher_is_better: bool = False
    decimals: int = 2
    arrow: bool = True
    latex_header: str | None = None


@dataclass
class Row:
    """One table row: its label cells (Method, and Train Data in Table 1) and a cell (or ``None``) per column key."""

    labels: list[str]
    cells: dict[str, Cell | None]
    ranked: bool = True


@dataclass
class Block:
    """Rows ranked together; ``sections`` are groups of rows separated by a rule (measured rows, paper rows)."""

    sections: list[list[Row]]

    @property
    def rows(self) -> list[Row]:
        return [row for section in self.sections for row in section]


@dataclass
class Table:
    """A whole table: label columns, numeric columns (optionally under group headers), blocks, caption and notes.

    ``column_groups`` is a list of ``(title, number_of_columns)`` spanning the numeric columns left to right; when
    given, LaTeX gets a two-line header with ``\\multicolumn`` and ``\\cmidrule`` like the paper's Tables 1 and 4.
    """

    number: int
    label: str
    caption: str
    label_headers: list[str]
    columns: list[Column]
    blocks: list[Block]
    column_groups: list[tuple[str, int]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.column_groups and sum(n for _, n in self.column_groups) != len(self.columns):
            raise ValueError(
                f"column_groups {self.column_groups} span {sum(n for _, n in self.column_groups)} columns, "
                f"the table has {len(self.columns)}"
            )
        for block in self.blocks:
            for row in block.rows:
                if len(row.labels) != len(self.label_headers):
                    raise ValueError(f"row {row.labels} needs {len(self.label_headers)} labels")
