"""Table model and rendering for ``mixdepth-tables``: cells, rows, blocks, best/second emphasis, Markdown and LaTeX.

The layout follows the paper's tables (booktabs rules, a ``\\midrule\\midrule`` between training-data blocks when a
block holds several sections, bold for the best and underline for the second best value of a column within a
block). Only measured rows are ranked: rows copied from the paper are shown for reference and never emphasised,
because they were measured on other data than ours.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = [
    "PAPER_TABLE1",
    "PAPER_TABLE2",
    "PAPER_TABLE3",
    "PAPER_TABLE4",
    "Cell",
    "Column",
    "Row",
    "Block",
    "Table",
    "rank_block",
    "render_markdown",
    "render_latex",
]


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
    data columns of Tables 2 and 3).
    """

    key: str
    header: str
    higher_is_better: bool = False
    decimals: int = 2
    arrow: bool = True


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


def _rounded(cell: Cell | None, decimals: int) -> float | None:
    return None if cell is None else round(cell.mean, decimals)


def rank_block(block: Block, column: Column) -> dict[int, str]:
    """Emphasis of the ranked rows of ``block`` in ``column``: ``{row position: "best" | "second"}``.

    Values are compared as displayed (rounded to the column's decimals), so equal-looking values share a rank.
    Nothing is marked for a single value (there is nothing to compare with); the second best is marked only when at
    least three ranked values are present: with two rows the "second" would merely be the other one (the paper's
    Tables 2 and 3 bold only).
    """
    values = {}
    for position, row in enumerate(block.rows):
        value = _rounded(row.cells.get(column.key), column.decimals)
        if row.ranked and value is not None:
            values[position] = value
    if len(values) < 2:
        return {}
    distinct = sorted(set(values.values()), reverse=column.higher_is_better)
    marks = {p: "best" for p, v in values.items() if v == distinct[0]}
    if len(values) >= 3 and len(distinct) >= 2:
        marks.update({p: "second" for p, v in values.items() if v == distinct[1]})
    return marks


def _format_number(cell: Cell, column: Column) -> str:
    return f"{cell.mean:.{column.decimals}f}"


def _count_suffix(cell: Cell) -> str:
    return f" (n={cell.count})" if cell.count > 1 else ""


# ----------------------------------------------------------------------------------------------------- Markdown
def _markdown_header(column: Column) -> str:
    if not column.arrow:
        return column.header
    return f"{column.header} {'↑' if column.higher_is_better else '↓'}"


def render_markdown(table: Table) -> str:
    """GitHub-flavoured Markdown: caption line, pipe table (bold ``**x**``, underline ``<u>x</u>``), notes."""
    lines = [f"**Table {table.number}.** {table.caption}", ""]
    if table.column_groups:
        spans, start = [], 0
        for title, count in table.column_groups:
            names = ", ".join(c.header for c in table.columns[start : start + count])
            spans.append(f"{title}: {names}")
            start += count
        lines += ["; ".join(spans) + ".", ""]
    headers = [*table.label_headers, *(_markdown_header(c) for c in table.columns)]
    lines.append("| " + " | ".join(headers) + " |")
    lines.append("|" + "|".join([":---"] * len(table.label_headers) + ["---:"] * len(table.columns)) + "|")
    for block in table.blocks:
        marks = {column.key: rank_block(block, column) for column in table.columns}
        for position, row in enumerate(block.rows):
            cells = []
            for column in table.columns:
                cell = row.cells.get(column.key)
                if cell is None:
                    cells.append("")
                    continue
                text = _format_number(cell, column)
                mark = marks[column.key].get(position)
                if mark == "best":
                    text = f"**{text}**"
                elif mark == "second":
                    text = f"<u>{text}</u>"
                cells.append(text + _count_suffix(cell))
            lines.append("| " + " | ".join([*row.labels, *cells]) + " |")
    if table.notes:
        lines.append("")
        lines += [f"- {note}" for note in table.notes]
    return "\n".join(lines) + "\n"


# -------------------------------------------------------------------------------------------------------- LaTeX
_LATEX_SPECIAL = {"&": r"\&", "%": r"\%", "_": r"\_", "#": r"\#", "$": r"\$", "{": r"\{", "}": r"\}"}


def _latex_escape(text: str) -> str:
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in text)


def _latex_header(column: Column) -> str:
    text = _latex_escape(column.header)
    if column.arrow:
        text += r"$\uparrow$" if column.higher_is_better else r"$\downarrow$"
    return text


def _latex_rows(table: Table, indent: str) -> list[str]:
    lines = []
    separator = r"\midrule\midrule" if any(len(b.sections) > 1 for b in table.blocks) else r"\midrule"
    for index, block in enumerate(table.blocks):
        if index:
            lines.append(indent + separator)
        marks = {column.key: rank_block(block, column) for column in table.columns}
        position = 0
        for section_index, section in enumerate(block.sections):
            if section_index:
                lines.append(indent + r"\midrule")
            for row in section:
                cells = []
                for column in table.columns:
                    cell = row.cells.get(column.key)
                    if cell is None:
                        cells.append("")
                        continue
                    text = _format_number(cell, column)
                    mark = marks[column.key].get(position)
                    if mark == "best":
                        text = rf"\textbf{{{text}}}"
                    elif mark == "second":
                        text = rf"\underline{{{text}}}"
                    cells.append(text + _count_suffix(cell))
                lines.append(indent + " & ".join([*(_latex_escape(x) for x in row.labels), *cells]) + r" \\")
                position += 1
    return lines


def render_latex(table: Table) -> str:
    """A LaTeX ``table`` float with a booktabs ``tabular`` laid out like the paper's (needs ``booktabs``, and
    ``multirow`` + ``graphicx`` for tables with column groups)."""
    n_labels, n_columns = len(table.label_headers), len(table.columns)
    spec = "l" + "c" * (n_labels - 1 + n_columns)
    inner = "    " * 3 if table.column_groups else "    " * 2
    lines = [
        "% Generated by mixdepth-tables. Needs \\usepackage{booktabs}"
        + (", \\usepackage{multirow} and \\usepackage{graphicx}." if table.column_groups else "."),
        r"\begin{table}",
        r"    \centering",
    ]
    if table.column_groups:
        lines.append(r"    \resizebox{\textwidth}{!}{")
    lines.append(inner[:-4] + rf"\begin{{tabular}}{{{spec}}}")
    lines.append(inner + r"\toprule")
    if table.column_groups:
        # Two header lines: the Method cell spans both, further label headers split over the two lines (the
        # paper's "Train / Data"), group titles over their metric columns.
        first = [rf"\multirow{{2}}{{*}}{{{_latex_escape(table.label_headers[0])}}}"]
        second = [""]
        for header in table.label_headers[1:]:
            words = header.split(" ", 1)
            first.append(_latex_escape(words[0]))
            second.append(_latex_escape(words[1]) if len(words) > 1 else "")
        rules, start = [], n_labels + 1
        for title, count in table.column_groups:
            first.append(rf"\multicolumn{{{count}}}{{c}}{{{_latex_escape(title)}}}")
            rules.append(rf"\cmidrule(lr){{{start}-{start + count - 1}}}")
            start += count
        second += [_latex_header(c) for c in table.columns]
        lines.append(inner + " & ".join(first) + r" \\")
        lines.append(inner + " ".join(rules))
        lines.append(inner + " & ".join(second) + r" \\")
    else:
        headers = [_latex_escape(h) for h in table.label_headers] + [_latex_header(c) for c in table.columns]
        lines.append(inner + " & ".join(headers) + r" \\")
    lines.append(inner + r"\midrule")
    lines += _latex_rows(table, inner)
    lines.append(inner + r"\bottomrule")
    lines.append(inner[:-4] + r"\end{tabular}")
    if table.column_groups:
        lines.append(r"    }")
    caption = " ".join([table.caption, *table.notes])
    lines.append(rf"    \caption{{{_latex_escape(caption)}}}")
    lines.append(rf"    \label{{{table.label}}}")
    lines.append(r"\end{table}")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------- paper reference figures
# The paper's published figures (seed Tables 1-4; REFERENCE.md section 6), shown as "(paper)" reference rows.
# Table 1 and 4 values are in the column order MAE, RMSE, AbsRel, LogSI, Chamfer, F-Score, IoU.
PAPER_TABLE1: dict[str, list[tuple[str, tuple[float, ...]]]] = {
    "M": [
        ("SfM-Learner", (1.98, 4.57, 10.69, 15.80, 0.73, 44.77, 30.03)),
        ("Klodt", (1.96, 4.54, 10.49, 15.86, 0.72, 45.26, 30.40)),
        ("Monodepth2", (1.84, 4.11, 8.82, 13.10, 0.71, 46.64, 31.62)),
        ("Johnston", (1.83, 3.99, 8.85, 12.89, 0.71, 45.72, 30.78)),
        ("HR-Depth", (1.80, 4.04, 8.65, 12.75, 0.69, 47.35, 32.10)),
        ("Ours MD2", (1.81, 4.14, 8.92, 13.35, 0.68, 46.52, 31.53)),
        ("Ours HR-Depth", (1.76, 4.08, 8.50, 12.86, 0.66, 48.46, 33.11)),
    ],
    "S": [
        ("Garg", (1.60, 3.75, 7.65, 11.39, 0.60, 53.28, 37.33)),
        ("Monodepth", (1.61, 3.72, 7.73, 11.57, 0.64, 51.25, 35.45)),
        ("SuperDepth", (1.64, 3.77, 7.81, 11.63, 0.63, 52.30, 36.40)),
        ("Ours MD2", (1.56, 3.63, 7.37, 11.42, 0.60, 52.32, 36.75)),
        ("Ours HR-Depth", (1.52, 3.55, 7.17, 11.03, 0.58, 53.57, 37.85)),
    ],
    "MS": [
        ("Depth-VO-Feat", (1.63, 3.72, 7.70, 11.64, 0.62, 52.01, 36.15)),
        ("Monodepth2", (1.61, 3.62, 7.90, 10.99, 0.64, 50.50, 34.98)),
        ("FeatDepth", (1.60, 3.60, 7.80, 11.01, 0.65, 49.99, 34.51)),
        ("CADepth", (1.63, 3.60, 8.09, 10.84, 0.66, 49.32, 34.06)),
        ("DiffNet", (1.62, 3.63, 7.97, 10.93, 0.65, 49.63, 34.23)),
        ("HR-Depth", (1.58, 3.56, 7.70, 10.68, 0.62, 51.49, 35.93)),
        ("Ours MD2", (1.57, 3.72, 7.39, 11.37, 0.62, 51.90, 36.29)),
        ("Ours HR-Depth", (1.54, 3.71, 7.28, 11.26, 0.61, 52.40, 36.77)),
    ],
}
# Tables 2 and 3: method label -> {mode: value}.
PAPER_TABLE2 = {
    "MD2": {"M": 0.499, "MS": 0.520, "S": 0.509},
    "Ours MD2": {"M": 0.350, "MS": 0.336, "S": 0.387},
    "HR-Depth": {"M": 0.471, "MS": 0.456, "S": 0.516},
    "Ours HR-Depth": {"M": 0.373, "MS": 0.357, "S": 0.385},
}
PAPER_TABLE3 = {
    "MD2": {"M": 3.53, "MS": 3.70, "S": 3.68},
    "Ours MD2": {"M": 3.31, "MS": 3.12, "S": 3.19},
    "HR-Depth": {"M": 2.86, "MS": 2.97, "S": 3.08},
    "Ours HR-Depth": {"M": 2.88, "MS": 2.72, "S": 2.79},
}
# Table 4 (MD2 decoder, monocular training); the paper gives no numbers for the constant colour variance.
PAPER_TABLE4 = [
    ("Ours MD2", (1.81, 4.14, 8.92, 13.35, 0.68, 46.52, 31.53)),
    ("1 Constant", (1.82, 4.12, 8.96, 13.29, 0.69, 46.08, 31.18)),
    ("2 Constants", (1.82, 4.13, 8.98, 13.33, 0.69, 45.92, 31.08)),
]
