"""mixdepth-tables: run discovery and classification, the golden layout of Tables 1-4, Table 5, and a real
run directory."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from mixdepth.cli.tables import main as tables_main
from mixdepth.cli.train import train
from mixdepth.config import compose_config
from mixdepth.report.tables import Block, Cell, Column, Row, find_runs, generate_tables, rank_block

GOLDEN = Path(__file__).parent / "golden"
KEYS = ("MAE", "RMSE", "AbsRel", "LogSI", "Chamfer", "F-Score", "IoU")
TARGETS = {
    "mixture": "mixdepth.methods.MixtureMethod",
    "baseline": "mixdepth.methods.BaselineMethod",
    "md2": "mixdepth.networks.MD2Decoder",
    "hrdepth": "mixdepth.networks.HRDepthDecoder",
}


def _write_run(root: Path, name: str, model: str, decoder: str, mode: str, metrics: dict, variance="per_pixel",
               seed=0, dataset="mixdepth.data.synthetic.SyntheticDataset") -> Path:  # fmt: skip
    run = root / name
    run.mkdir(parents=True)
    model_node = {"_target_": TARGETS[model]}
    if model == "mixture":
        model_node["variance"] = {"variant": variance}
    config = {
        "seed": seed,
        "model": model_node,
        "decoder": {"_target_": TARGETS[decoder]},
        "mode": {"name": mode},
        "variance": {"variant": variance},
        "encoder": {"name": "convnext_base"},
        "data": {"datamodule": {"test": {"_target_": dataset, "seed": seed}}},
    }
    (run / "config.yaml").write_text(yaml.safe_dump(config))
    (run / "metrics.json").write_text(json.dumps({**metrics, "num_images": 4}))
    return run


def _metrics(values, edge_entropy=None, edge_comp=None) -> dict:
    out = dict(zip(KEYS, values, strict=True))
    if edge_entropy is not None:
        out["EdgeEntropy"] = edge_entropy
    if edge_comp is not None:
        out["EdgeComp"] = edge_comp
    return out


def _fake_runs(root: Path) -> Path:
    """Known numbers: two MD2/M seeds (averaged), missing Ours HR-Depth/M, an S block of two rows with a tie in
    RMSE, no MS runs, the four ablation variants, and directories that are not (classifiable) runs."""
    runs = root / "multirun"
    _write_run(runs, "0", "baseline", "md2", "M", _metrics((1.80, 4.10, 8.80, 13.10, 0.71, 46.60, 31.60), 0.500, 3.50))
    _write_run(runs, "1", "baseline", "md2", "M", _metrics((1.92, 4.30, 9.00, 13.30, 0.73, 46.00, 31.00), 0.520, 3.58),
               seed=1)  # fmt: skip
    _write_run(runs, "2", "mixture", "md2", "M", _metrics((1.81, 4.14, 8.92, 13.35, 0.68, 46.52, 31.53), 0.350, 3.31))
    _write_run(runs, "3", "baseline", "hrdepth", "M", _metrics((1.80, 4.04, 8.65, 12.75, 0.69, 47.35, 32.10), 0.471))
    _write_run(runs, "4", "mixture", "md2", "S", _metrics((1.56, 3.63, 7.37, 11.42, 0.60, 52.32, 36.75), 0.387, 3.19))
    _write_run(runs, "5", "baseline", "md2", "S", _metrics((1.60, 3.63, 7.65, 11.39, 0.64, 51.25, 35.45), 0.509))
    _write_run(runs, "6", "mixture", "md2", "M", _metrics((1.82, 4.12, 8.96, 13.29, 0.69, 46.08, 31.18)), "const1")
    _write_run(runs, "7", "mixture", "md2", "M", _metrics((1.82, 4.13, 8.98, 13.33, 0.69, 45.92, 31.08)), "const2")
    _write_run(runs, "8", "mixture", "md2", "M", _metrics((2.50, 5.00, 12.0, 18.00, 0.90, 40.00, 25.00)),
               "const_color")  # fmt: skip
    # An HR-Depth ablation run: neither in Table 1 (not per_pixel) nor in Table 4 (MD2 only).
    _write_run(runs, "9", "mixture", "hrdepth", "M", _metrics((9.0, 9.0, 9.0, 9.0, 9.0, 9.0, 9.0), 0.9), "const1")
    (runs / "not_a_run").mkdir()
    (runs / "not_a_run" / "metrics.json").write_text(json.dumps({"MAE": 99.0}))
    bad = _write_run(runs, "unknown_model", "baseline", "md2", "M", _metrics((99.0,) * 7))
    (bad / "config.yaml").write_text(yaml.safe_dump({"model": {"_target_": "some.OtherMethod"}}))
    return runs


GOLDEN_CASES = [(False, f"table{i}{ext}") for i in range(1, 5) for ext in (".md", ".tex")]
GOLDEN_CASES += [(True, f"table{i}{ext}") for i in (1, 2, 4) for ext in (".md", ".tex")]


@pytest.fixture(scope="module")
def fake_tables(tmp_path_factory):
    root = tmp_path_factory.mktemp("tables")
    runs = _fake_runs(root)
    generate_tables(runs, root / "plain")
    generate_tables(runs, root / "paper", paper_reference=True)
    return root


@pytest.mark.parametrize("paper,name", GOLDEN_CASES)
def test_layout_matches_golden_file(fake_tables, paper, name):
    produced = (fake_tables / ("paper" if paper else "plain") / name).read_text()
    golden = GOLDEN / (f"paper_{name}" if paper else name)
    if os.environ.get("MIXDEPTH_UPDATE_GOLDEN"):
        golden.parent.mkdir(exist_ok=True)
        golden.write_text(produced)
    assert produced == golden.read_text(), f"{name} differs from {golden}"


def _markdown_rows(text: str) -> dict[tuple[str, ...], list[str]]:
    """Rows of a Markdown table keyed by their label cells (Method, and Train Data when present)."""
    lines = [line for line in text.splitlines() if line.startswith("| ") and "---" not in line]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    n_labels = 2 if "Train Data" in header else 1
    rows = {}
    for line in lines[1:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[tuple(cells[:n_labels])] = cells[n_labels:]
    return rows


def test_cells_are_means_missing_runs_empty_and_emphasis_follows_direction(fake_tables):
    rows = _markdown_rows((fake_tables / "plain" / "table1.md").read_text())
    # Two seeds of MD2/M: the means (worked by hand), with the count.
    assert rows[("MD2", "M")] == ["1.86 (n=2)", "4.20 (n=2)", "<u>8.90</u> (n=2)", "<u>13.20</u> (n=2)",
                                   "0.72 (n=2)", "46.30 (n=2)", "31.30 (n=2)"]  # fmt: skip
    assert rows[("Ours HR-Depth", "M")] == [""] * 7
    assert all(cells == [""] * 7 for (method, mode), cells in rows.items() if mode == "MS")
    # M block: lowest MAE is HR-Depth (1.80, bold) then Ours MD2 (1.81, underlined); F-Score: highest is best.
    assert rows[("HR-Depth", "M")][0] == "**1.80**" and rows[("Ours MD2", "M")][0] == "<u>1.81</u>"
    assert rows[("HR-Depth", "M")][5] == "**47.35**" and rows[("Ours MD2", "M")][5] == "<u>46.52</u>"
    assert rows[("Ours MD2", "M")][4] == "**0.68**" and rows[("HR-Depth", "M")][4] == "<u>0.69</u>"
    # S block has two rows: ties share the bold, nothing is underlined.
    assert rows[("Ours MD2", "S")][1] == "**3.63**" and rows[("MD2", "S")][1] == "**3.63**"
    assert "<u>" not in "".join(cells for key, row in rows.items() if key[1] == "S" for cells in row)
    # Numbers of the HR-Depth const1 run (9.0) and of unclassifiable directories (99.0) appear nowhere.
    for name in ("table1.md", "table2.md", "table3.md", "table4.md"):
        text = (fake_tables / "plain" / name).read_text()
        assert "9.00" not in text and "99" not in text and "0.900" not in text


def test_edge_tables_and_ablation(fake_tables):
    entropy = _markdown_rows((fake_tables / "plain" / "table2.md").read_text())
    assert entropy[("MD2",)] == ["0.510 (n=2)", "", "0.509"]  # columns M, MS, S as in the paper
    assert entropy[("Ours MD2",)] == ["**0.350**", "", "**0.387**"]
    assert entropy[("HR-Depth",)] == ["0.471", "", ""]  # alone in its column: nothing to compare with
    completeness = _markdown_rows((fake_tables / "plain" / "table3.md").read_text())
    assert completeness[("MD2",)] == ["3.54 (n=2)", "", ""]
    assert completeness[("Ours MD2",)] == ["**3.31**", "", "3.19"]
    ablation = _markdown_rows((fake_tables / "plain" / "table4.md").read_text())
    assert list(ablation) == [("Ours MD2",), ("1 Constant",), ("2 Constants",), ("Const. colour var.",)]
    assert ablation[("Const. colour var.",)][0] == "2.50"
    assert ablation[("Ours MD2",)][0] == "**1.81**" and ablation[("1 Constant",)][0] == "<u>1.82</u>"
    paper = _markdown_rows((fake_tables / "paper" / "table4.md").read_text())
    assert paper[("1 Constant (paper)",)] == ["1.82", "4.12", "8.96", "13.29", "0.69", "46.08", "31.18"]


def test_paper_rows_are_reference_only(fake_tables):
    rows = _markdown_rows((fake_tables / "paper" / "table1.md").read_text())
    assert rows[("Ours HR-Depth (paper)", "M")] == ["1.76", "4.08", "8.50", "12.86", "0.66", "48.46", "33.11"]
    assert rows[("Garg (paper)", "S")][4] == "0.60"  # bold in the paper, but paper rows are never emphasised
    assert rows[("Ours HR-Depth", "M")] == [""] * 7  # a missing run stays empty even with paper figures present
    latex = (fake_tables / "paper" / "table1.tex").read_text()
    assert latex.count(r"\midrule\midrule") == 2 and r"\multirow{2}{*}{Method}" in latex
    assert r"\cmidrule(lr){3-6} \cmidrule(lr){7-9}" in latex and r"F-Score$\uparrow$" in latex
    # the same emphasis as the Markdown table: HR-Depth's best AbsRel (1.80) bold, Ours MD2's (1.81) underlined
    assert r"\textbf{1.80}" in latex and r"\underline{1.81}" in latex


def test_rank_block_hand_cases():
    column = Column("IoU", "IoU", higher_is_better=True, decimals=1)
    rows = [Row(["a"], {"IoU": Cell(30.04)}), Row(["b"], {"IoU": Cell(29.96)}), Row(["c"], {"IoU": Cell(10.0)})]
    rows.append(Row(["paper"], {"IoU": Cell(99.0)}, ranked=False))
    rows.append(Row(["missing"], {"IoU": None}))
    # 30.04 and 29.96 both display as 30.0: a shared best; the second is 10.0.
    assert rank_block(Block([rows]), column) == {0: "best", 1: "best", 2: "second"}
    assert rank_block(Block([rows[:1]]), column) == {}
    with pytest.raises(ValueError, match="count"):
        Cell(1.0, 0)


def test_groups_by_dataset_and_reads_eval_runs(tmp_path):
    runs = tmp_path / "runs"
    _write_run(runs, "train_run", "mixture", "md2", "S", _metrics((1.0,) * 7))
    eval_dir = runs / "eval_run"
    eval_dir.mkdir()
    train_config = yaml.safe_load((runs / "train_run" / "config.yaml").read_text())
    eval_config = {"eval": {"data": {"name": "vkitti2"}}, "train": train_config}
    (eval_dir / "eval_config.json").write_text(json.dumps(eval_config))
    (eval_dir / "metrics.json").write_text(json.dumps({**_metrics((2.0,) * 7), "EdgeComp": 2.5}))
    found = {run.path.name: run for run in find_runs(runs)}
    assert found["train_run"].dataset == "synthetic" and found["eval_run"].dataset == "vkitti2"
    assert (found["eval_run"].model, found["eval_run"].decoder, found["eval_run"].mode) == ("mixture", "md2", "S")
    assert tables_main([str(runs), "-o", str(tmp_path / "out")]) == 0
    vkitti = _markdown_rows((tmp_path / "out" / "vkitti2" / "table3.md").read_text())
    assert vkitti[("Ours MD2",)] == ["", "", "2.50"]
    assert "VKITTIv2" in (tmp_path / "out" / "vkitti2" / "table3.md").read_text()
    assert (tmp_path / "out" / "synthetic" / "table1.tex").is_file()
    assert tables_main([str(tmp_path / "missing"), "-o", str(tmp_path / "x")]) == 1


# --------------------------------------------------------------------------------------------- real tiny runs
TINY = ["debug=limit", "encoder=convnext_atto", "data.height=64", "data.width=96", "data.batch_size=2",
        "trainer.max_epochs=1", "trainer.limit_train_batches=1", "data.val_samples=2", "data.test_samples=2",
        "mode=S"]  # fmt: skip


def _check_real_tables(out: Path, runs_root: Path) -> None:
    for i in range(1, 5):
        assert (out / f"table{i}.md").is_file() and (out / f"table{i}.tex").is_file()
    rows = _markdown_rows((out / "table1.md").read_text())
    for method in ("MD2", "Ours MD2"):
        measured = [run for run in find_runs(runs_root) if run.mode == "S"]
        model = "baseline" if method == "MD2" else "mixture"
        (run,) = [r for r in measured if r.model == model]
        assert rows[(method, "S")][0].strip("*<u>/") == f"{run.metrics['MAE']:.2f}"
    assert rows[("HR-Depth", "S")] == [""] * 7
    entropy = _markdown_rows((out / "table2.md").read_text())
    assert entropy[("Ours MD2",)][2] != "" and entropy[("Ours MD2",)][0] == ""


def test_tables_from_two_real_training_runs(tmp_path):
    runs = tmp_path / "runs"
    for index, model in enumerate(("mixture", "baseline")):
        train(compose_config("train", [*TINY, f"model={model}"], output_dir=runs / str(index)))
    assert tables_main([str(runs), "-o", str(tmp_path / "tables")]) == 0
    _check_real_tables(tmp_path / "tables", runs)


@pytest.mark.slow
def test_tables_from_a_hydra_multirun(tmp_path):
    sweep = tmp_path / "multirun"
    command = [sys.executable, "-m", "mixdepth.cli.train", "-m", *TINY, "model=mixture,baseline",
               f"hydra.sweep.dir={sweep}"]  # fmt: skip
    checkout = str(Path(__file__).resolve().parent.parent)  # this mixdepth, not whichever one is installed
    env = {
        **os.environ,
        "MIXDEPTH_ROOT": str(tmp_path),
        "PYTHONPATH": os.pathsep.join([checkout, os.environ.get("PYTHONPATH", "")]),
    }
    done = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    assert tables_main([str(sweep), "-o", str(tmp_path / "tables")]) == 0
    _check_real_tables(tmp_path / "tables", sweep)


def test_ablation_mode_auto_is_the_mode_with_the_variants(tmp_path):
    # Per-pixel mixtures in M and S, the ablation variants in S only: Table 4 must be the S ablation.
    runs = tmp_path / "runs"
    values = (1.0, 2.0, 3.0, 4.0, 0.5, 40.0, 30.0)
    _write_run(runs, "m", "mixture", "md2", "M", _metrics(values))
    _write_run(runs, "s", "mixture", "md2", "S", _metrics((1.5, *values[1:])))
    for variant in ("const1", "const2", "const_color"):
        _write_run(runs, variant, "mixture", "md2", "S", _metrics((2.0, *values[1:])), variant)
    generate_tables(runs, tmp_path / "tables")
    table4 = (tmp_path / "tables" / "table4.md").read_text()
    assert "training data S" in table4
    rows = _markdown_rows(table4)
    assert rows[("Ours MD2",)][0].strip("*") == "1.50" and rows[("1 Constant",)][0].strip("*<u>/") == "2.00"


def test_monodepth2_table_averages_its_metrics_and_ranks_accuracies_higher_is_better(tmp_path):
    extra = {"SqRel": 1.0, "RMSElog": 0.2, "Delta1": 0.8, "Delta2": 0.9, "Delta3": 0.95}
    _write_run(tmp_path, "a", "baseline", "md2", "M", {**_metrics((1.0,) * 7), **extra})
    _write_run(tmp_path, "b", "baseline", "md2", "M", {**_metrics((1.0,) * 7), **extra, "SqRel": 2.0}, seed=1)
    better = {**extra, "SqRel": 0.5, "Delta1": 0.85}
    _write_run(tmp_path, "c", "mixture", "md2", "M", {**_metrics((1.0,) * 7), **better})
    _write_run(tmp_path, "d", "baseline", "hrdepth", "M", _metrics((1.0,) * 7))  # an older run: empty cells
    generate_tables(tmp_path, tmp_path / "tables")
    text = (tmp_path / "tables" / "table5.md").read_text()
    assert "Monodepth2" in text and "δ < 1.25² ↑" in text
    # LaTeX gets the header as mathematics (a bare ^ or < would not compile in text mode)
    latex = (tmp_path / "tables" / "table5.tex").read_text()
    assert r"$\delta < 1.25^2$" in latex and "1.25²" not in latex
    rows = _markdown_rows(text)
    # columns: AbsRel, SqRel, RMSE, RMSElog, Delta1, Delta2, Delta3
    assert rows[("MD2", "M")][1] == "1.50 (n=2)" and rows[("Ours MD2", "M")][1] == "**0.50**"
    assert rows[("Ours MD2", "M")][4] == "**0.850**" and rows[("MD2", "M")][4] == "0.800 (n=2)"
    old_run = rows[("HR-Depth", "M")]  # has AbsRel and RMSE only
    assert old_run[0] != "" and old_run[2] != "" and [old_run[i] for i in (1, 3, 4, 5, 6)] == [""] * 5
