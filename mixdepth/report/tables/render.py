"""Rendering of the table model (:mod:`.model`): best/second emphasis, Markdown and LaTeX.

The layout follows the paper's tables (booktabs rules, a ``\\midrule\\midrule`` between training-data blocks when a
block holds several sections, bold for the best and underline for the second best value of a column within a
block). Only measured rows are ranked: rows copied from the paper are shown for reference and never emphasised,
because they were measured on other data than ours.
"""

from __future__ import annotations

from mixdepth.report.tables.model import Block, Cell, Column, Table

__all__ = ["rank_block", "render_markdown", "render_latex"]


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
            cells = _marked_cells(row, table.columns, marks, position, _MARKDOWN_MARKS)
            lines.append("| " + " | ".join([*row.labels, *cells]) + " |")
    if table.notes:
        lines.append("")
        lines += [f"- {note}" for note in table.notes]
    return "\n".join(lines) + "\n"


# How the best and second-best value of a block are emphasised, per output format ("{}" is the number).
_MARKDOWN_MARKS = {"best": "**{}**", "second": "<u>{}</u>"}
_LATEX_MARKS = {"best": r"\textbf{{{}}}", "second": r"\underline{{{}}}"}


def _marked_cells(row, columns, marks: dict, position: int, emphasis: dict[str, str]) -> list[str]:
    """The formatted cells of one row, best / second values emphasised with ``emphasis``, counts appended."""
    cells = []
    for column in columns:
        cell = row.cells.get(column.key)
        if cell is None:
            cells.append("")
            continue
        text = _format_number(cell, column)
        mark = marks[column.key].get(position)
        if mark in emphasis:
            text = emphasis[mark].format(text)
        cells.append(text + _count_suffix(cell))
    return cells


# -------------------------------------------------------------------------------------------------------- LaTeX
_LATEX_SPECIAL = {"&": r"\&", "%": r"\%", "_": r"\_", "#": r"\#", "$": r"\$", "{": r"\{", "}": r"\}"}


def _latex_escape(text: str) -> str:
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in text)


def _latex_header(column: Column) -> str:
    text = column.latex_header if column.latex_header is not None else _latex_escape(column.header)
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
                cells = _marked_cells(row, table.columns, marks, position, _LATEX_MARKS)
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
