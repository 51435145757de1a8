"""Computation of the paper's Tables 1-4 and Table 5 from classified runs (:mod:`.runs`) by their spec
(:mod:`.spec`), and the files ``mixdepth-tables`` writes: Markdown and LaTeX per table (:mod:`.render`) and an
index of the runs used."""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from mixdepth.report.tables.model import Block, Cell, Column, Row, Table
from mixdepth.report.tables.render import render_latex, render_markdown
from mixdepth.report.tables.runs import RunRecord, find_runs
from mixdepth.report.tables.spec import (
    ABLATION,
    DATASET_TITLES,
    EDGE_TABLE_MODES,
    EDGE_TABLES,
    IMAGE_COLUMNS,
    METHODS,
    METRIC_GROUPS,
    MODES,
    MONODEPTH2_COLUMNS,
    PAPER_TABLE1,
    PAPER_TABLE4,
    POINT_COLUMNS,
)

__all__ = ["build_tables", "write_tables", "generate_tables"]


def _cell(runs: Iterable[RunRecord], key: str) -> Cell | None:
    values = [run.metrics[key] for run in runs if key in run.metrics]
    return Cell(sum(values) / len(values), len(values)) if values else None


def _select(runs: list[RunRecord], **fields: Any) -> list[RunRecord]:
    return [run for run in runs if all(getattr(run, name) == value for name, value in fields.items())]


def _method_runs(runs: list[RunRecord], model: str, decoder: str, mode: str) -> list[RunRecord]:
    chosen = _select(runs, model=model, decoder=decoder, mode=mode)
    return [run for run in chosen if model == "baseline" or run.variance == "per_pixel"]


def _metric_row(labels: list[str], runs: list[RunRecord], keys: Iterable[str]) -> Row:
    return Row(labels, {key: _cell(runs, key) for key in keys})


def _paper_row(labels: list[str], values: Iterable[float], keys: Iterable[str]) -> Row:
    return Row(labels, {k: Cell(v) for k, v in zip(keys, values, strict=True)}, ranked=False)


def _common_notes(paper_reference: bool, dataset_title: str) -> list[str]:
    notes = [
        "Bold: best, underlined: second best per column within each block (measured rows only).",
        "(n=k): mean of k runs. Empty cell: no run found.",
    ]
    if paper_reference:
        notes.append(f"Rows marked (paper) are the paper's published figures, not measured on {dataset_title}.")
    return notes


def _method_blocks(runs: list[RunRecord], keys: list[str], paper: dict | None) -> list[Block]:
    """Per mode, a block of the measured methods (and, given ``paper``, its rows by mode)."""
    blocks = []
    for mode in MODES:
        measured = [_metric_row([label, mode], _method_runs(runs, m, d, mode), keys) for m, d, label in METHODS]
        sections = [measured]
        if paper is not None:
            sections.append([_paper_row([f"{name} (paper)", mode], v, keys) for name, v in paper[mode]])
        blocks.append(Block(sections))
    return blocks


def _table1(runs: list[RunRecord], dataset_title: str, paper_reference: bool) -> Table:
    keys = [c.key for c in IMAGE_COLUMNS + POINT_COLUMNS]
    blocks = _method_blocks(runs, keys, PAPER_TABLE1 if paper_reference else None)
    return Table(
        number=1,
        label="tab:KEB",
        caption=f"Image and point-cloud metrics on {dataset_title} by method and training data "
        "(M: monocular video, S: stereo pairs, MS: both).",
        label_headers=["Method", "Train Data"],
        columns=IMAGE_COLUMNS + POINT_COLUMNS,
        column_groups=METRIC_GROUPS,
        blocks=blocks,
        notes=_common_notes(paper_reference, dataset_title),
    )


def _table5(runs: list[RunRecord], dataset_title: str) -> Table:
    """Monodepth2's metric set by method and training data (no paper rows: the paper does not report it)."""
    blocks = _method_blocks(runs, [c.key for c in MONODEPTH2_COLUMNS], None)
    return Table(
        number=5,
        label="tab:monodepth2_metrics",
        caption=f"Monodepth2's metric set on {dataset_title} by method and training data (not a table of the paper; "
        "AbsRel in %, SqRel and RMSE in metres, accuracies as fractions).",
        label_headers=["Method", "Train Data"],
        columns=MONODEPTH2_COLUMNS,
        blocks=blocks,
        notes=_common_notes(False, dataset_title),
    )


def _edge_table(
    runs: list[RunRecord], metric: str, decimals: int, paper: dict, paper_reference: bool
) -> tuple[list[Block], list[Column]]:
    columns = [Column(mode, mode, decimals=decimals, arrow=False) for mode in EDGE_TABLE_MODES]
    blocks = []
    for decoder in ("md2", "hrdepth"):
        methods = [(m, label) for m, d, label in METHODS if d == decoder]
        measured = [
            Row([label], {c.key: _cell(_method_runs(runs, model, decoder, c.key), metric) for c in columns})
            for model, label in methods
        ]
        sections = [measured]
        if paper_reference:
            sections.append(
                [
                    Row([f"{label} (paper)"], {k: Cell(v) for k, v in paper[label].items()}, False)
                    for _, label in methods
                ]
            )
        blocks.append(Block(sections))
    return blocks, columns


def _edge_metric_table(runs: list[RunRecord], dataset_title: str, paper_reference: bool, number: int) -> Table:
    metric, label, decimals, paper, caption = EDGE_TABLES[number]
    blocks, columns = _edge_table(runs, metric, decimals, paper, paper_reference)
    return Table(
        number=number,
        label=label,
        caption=caption.format(dataset=dataset_title),
        label_headers=["Method"],
        columns=columns,
        blocks=blocks,
        notes=_common_notes(paper_reference, dataset_title),
    )


def _table2(runs: list[RunRecord], dataset_title: str, paper_reference: bool) -> Table:
    return _edge_metric_table(runs, dataset_title, paper_reference, 2)


def _table3(runs: list[RunRecord], dataset_title: str, paper_reference: bool) -> Table:
    return _edge_metric_table(runs, dataset_title, paper_reference, 3)


def _ablation_mode(runs: list[RunRecord], requested: str) -> str:
    if requested != "auto":
        if requested not in MODES:
            raise ValueError(f"ablation_mode must be 'auto' or one of {MODES}, got {requested!r}")
        return requested
    # The mode with the most variance variants among the MD2 mixture runs (the first such mode on a tie).
    variants = {
        mode: {run.variance for run in _select(runs, model="mixture", decoder="md2", mode=mode)} for mode in MODES
    }
    best = max(MODES, key=lambda mode: len(variants[mode]))
    return best if variants[best] else "M"


def _table4(runs: list[RunRecord], dataset_title: str, paper_reference: bool, ablation_mode: str) -> Table:
    mode = _ablation_mode(runs, ablation_mode)
    keys = [c.key for c in IMAGE_COLUMNS + POINT_COLUMNS]
    mixture = _select(runs, model="mixture", decoder="md2", mode=mode)
    measured = [_metric_row([label], _select(mixture, variance=variant), keys) for variant, label in ABLATION]
    sections = [measured]
    if paper_reference:
        sections.append([_paper_row([f"{name} (paper)"], values, keys) for name, values in PAPER_TABLE4])
    notes = _common_notes(paper_reference, dataset_title)
    if paper_reference and mode != "M":
        notes.append("The paper's ablation rows are for monocular (M) training.")
    return Table(
        number=4,
        label="tab:ablation",
        caption=f"Ablation on {dataset_title} (MD2 decoder, training data {mode}): one variance prediction per pixel "
        "(Ours MD2), 1 constant variance for both components (1 Constant), 1 constant variance for each component "
        "(2 Constants), and constant colour variance without propagation (Const. colour var.).",
        label_headers=["Method"],
        columns=IMAGE_COLUMNS + POINT_COLUMNS,
        column_groups=METRIC_GROUPS,
        blocks=[Block(sections)],
        notes=notes,
    )


def build_tables(
    runs: list[RunRecord], dataset: str, paper_reference: bool = False, ablation_mode: str = "auto"
) -> dict[str, Table]:
    """Tables 1-4 (keys ``table1`` ... ``table4``) from ``runs`` evaluated on ``dataset``, and ``table5``:
    Monodepth2's metric set (AbsRel, SqRel, RMSE, RMSElog, the three accuracies), which the paper does not report.

    Args:
        runs: runs of one dataset and encoder (see :func:`find_runs`); others are ignored by the caller's choice.
        dataset: dataset name used in the captions.
        paper_reference: add the paper's figures as unranked "(paper)" rows.
        ablation_mode: training mode of Table 4 (``"auto"``: M if an MD2 mixture run with M exists, else S, MS).
    """
    title = DATASET_TITLES.get(dataset, dataset)
    return {
        "table1": _table1(runs, title, paper_reference),
        "table2": _table2(runs, title, paper_reference),
        "table3": _table3(runs, title, paper_reference),
        "table4": _table4(runs, title, paper_reference, ablation_mode),
        "table5": _table5(runs, title),
    }


def write_tables(tables: dict[str, Table], output_dir: str | Path) -> list[Path]:
    """Write ``<name>.md`` and ``<name>.tex`` for every table; returns the written paths."""
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, table in tables.items():
        for suffix, render in ((".md", render_markdown), (".tex", render_latex)):
            path = output_dir / f"{name}{suffix}"
            path.write_text(render(table))
            written.append(path)
    return written


_IGNORED_KEYS = {"seed", "paths", "output_dir", "dirpath", "save_dir", "ckpt_path", "task_name", "hydra"}


def _flatten(node: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(node, dict):
        out = {}
        for key, value in node.items():
            if str(key) not in _IGNORED_KEYS:
                out.update(_flatten(value, f"{prefix}{key}."))
        return out
    return {prefix[:-1]: json.dumps(node, sort_keys=True, default=str)}


def _config_differences(runs: list[RunRecord]) -> list[str]:
    flat = [_flatten(run.config) for run in runs]
    keys = set().union(*flat)
    return sorted(k for k in keys if len({f.get(k) for f in flat}) > 1)


def _runs_index(runs: list[RunRecord]) -> tuple[str, list[str]]:
    """A Markdown list of the runs used and warnings for cells that average runs with different configs."""
    lines = ["| run | dataset | encoder | model | decoder | mode | variance |", "|---|---|---|---|---|---|---|"]
    cells: dict[tuple, list[RunRecord]] = defaultdict(list)
    for run in runs:
        lines.append(
            f"| {run.path} | {run.dataset} | {run.encoder} | {run.model} | {run.decoder} | {run.mode} | "
            f"{run.variance or ''} |"
        )
        cells[(run.dataset, run.encoder, run.model, run.decoder, run.mode, run.variance)].append(run)
    warnings = []
    for key, members in cells.items():
        if len(members) > 1:
            differing = _config_differences(members)
            if differing:
                shown = ", ".join(differing[:8]) + (" ..." if len(differing) > 8 else "")
                warnings.append(f"{len(members)} runs averaged for {key} differ in more than the seed: {shown}")
    if warnings:
        lines += ["", *[f"- warning: {w}" for w in warnings]]
    return "\n".join(lines) + "\n", warnings


def generate_tables(
    runs_dir: str | Path,
    output_dir: str | Path,
    paper_reference: bool = False,
    dataset: str | None = None,
    encoder: str | None = None,
    ablation_mode: str = "auto",
) -> dict[str, list[Path]]:
    """Find the runs under ``runs_dir`` and write Tables 1-5 (Markdown and LaTeX) plus ``runs.md`` under
    ``output_dir``.

    Runs are grouped by (evaluation dataset, encoder). One group is written to ``output_dir`` itself; several go to
    ``output_dir/<dataset>`` (``<dataset>_<encoder>`` when a dataset was evaluated with several encoders).
    ``dataset`` / ``encoder`` keep only matching runs. Without any run, empty tables are written (paper rows
    only if asked).

    Returns:
        ``{group name: written paths}``.
    """
    runs = find_runs(runs_dir)
    if dataset is not None:
        runs = [run for run in runs if run.dataset == dataset.lower()]
    if encoder is not None:
        runs = [run for run in runs if run.encoder == encoder]
    groups: dict[tuple[str, str], list[RunRecord]] = defaultdict(list)
    for run in runs:
        groups[(run.dataset, run.encoder)].append(run)
    if not groups:
        groups[(dataset.lower() if dataset else "unknown", encoder or "")] = []
    output_dir = Path(output_dir)
    encoders_per_dataset: dict[str, set[str]] = defaultdict(set)
    for ds, enc in groups:
        encoders_per_dataset[ds].add(enc)
    written = {}
    for (ds, enc), members in sorted(groups.items()):
        name = ds if len(encoders_per_dataset[ds]) == 1 else f"{ds}_{enc}"
        target = output_dir if len(groups) == 1 else output_dir / name
        paths = write_tables(build_tables(members, ds, paper_reference, ablation_mode), target)
        index, warnings = _runs_index(members)
        (target / "runs.md").write_text(index)
        for warning in warnings:
            print(f"warning: {warning}", file=sys.stderr)
        written[name] = [*paths, target / "runs.md"]
    return written
