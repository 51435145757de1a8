"""Regenerate the paper's Tables 1-4, and Table 5 (Monodepth2's metric set), from a directory of runs
(``mixdepth-tables``).

A *run* is a directory holding ``metrics.json`` next to either ``config.yaml`` (a training run, evaluated on its
test split) or ``eval_config.json`` (a ``mixdepth-eval`` run: the model from its ``train`` part, the evaluation
data from its ``eval`` part). Each run is classified by model (``mixture`` / ``baseline``), decoder (``md2`` /
``hrdepth``), training mode (M / S / MS), variance variant and the dataset it was evaluated on; runs of one dataset
and encoder make one set of tables. Several runs in one cell (seeds) are averaged and the count is shown; a cell
without runs stays empty.

Modules, along the seams: :mod:`.spec` (what each table holds), :mod:`.runs` (finding and classifying runs),
:mod:`.build` (computing the tables and writing them), :mod:`.model` (cells, rows, blocks, tables) and
:mod:`.render` (emphasis, Markdown, LaTeX).
"""

from mixdepth.report.tables.build import build_tables, generate_tables, write_tables
from mixdepth.report.tables.model import Block, Cell, Column, Row, Table
from mixdepth.report.tables.render import rank_block, render_latex, render_markdown
from mixdepth.report.tables.runs import RunRecord, classify_config, dataset_name, find_runs
from mixdepth.report.tables.spec import MODES, PAPER_TABLE1, PAPER_TABLE2, PAPER_TABLE3, PAPER_TABLE4

__all__ = [
    "MODES",
    "PAPER_TABLE1",
    "PAPER_TABLE2",
    "PAPER_TABLE3",
    "PAPER_TABLE4",
    "RunRecord",
    "classify_config",
    "dataset_name",
    "find_runs",
    "build_tables",
    "write_tables",
    "generate_tables",
    "Cell",
    "Column",
    "Row",
    "Block",
    "Table",
    "rank_block",
    "render_markdown",
    "render_latex",
]
