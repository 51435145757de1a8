"""What the paper's Tables 1-4 (and this project's Table 5, Monodepth2's metric set) hold: block and column
order, the methods and ablation variants compared, metric columns, captions of the edge tables, and the paper's
published figures shown as "(paper)" reference rows."""

from __future__ import annotations

from mixdepth.report.tables.model import Column

__all__ = [
    "MODES",
    "EDGE_TABLE_MODES",
    "METHODS",
    "ABLATION",
    "IMAGE_COLUMNS",
    "POINT_COLUMNS",
    "METRIC_GROUPS",
    "MONODEPTH2_COLUMNS",
    "DATASET_TITLES",
    "EDGE_TABLES",
    "PAPER_TABLE1",
    "PAPER_TABLE2",
    "PAPER_TABLE3",
    "PAPER_TABLE4",
]

MODES = ("M", "S", "MS")  # Table 1 block order
EDGE_TABLE_MODES = ("M", "MS", "S")  # column order of Tables 2 and 3
METHODS = (("baseline", "md2", "MD2"), ("mixture", "md2", "Ours MD2"), ("baseline", "hrdepth", "HR-Depth"))
METHODS += (("mixture", "hrdepth", "Ours HR-Depth"),)
ABLATION = (("per_pixel", "Ours MD2"), ("const1", "1 Constant"), ("const2", "2 Constants"))
ABLATION += (("const_color", "Const. colour var."),)

IMAGE_COLUMNS = [Column(k, k) for k in ("MAE", "RMSE", "AbsRel", "LogSI")]
POINT_COLUMNS = [Column("Chamfer", "Chamfer"), Column("F-Score", "F-Score", True), Column("IoU", "IoU", True)]
METRIC_GROUPS = [("Image-based", 4), ("Pointcloud-based", 3)]
# Not a table of the paper: the metric set Monodepth2's users compare against, in its units and column order.
MONODEPTH2_COLUMNS = [Column(k, k) for k in ("AbsRel", "SqRel", "RMSE", "RMSElog")]
MONODEPTH2_COLUMNS += [
    Column(f"Delta{k}", f"δ < 1.25{power}", True, 3, latex_header=f"$\\delta < 1.25^{k}$")
    for k, power in ((1, ""), (2, "²"), (3, "³"))
]

DATASET_TITLES = {
    "kitti": "KITTI",
    "kitti_benchmark": "the KITTI Eigen Benchmark test set",
    "vkitti2": "VKITTIv2",
    "synthetic": "the synthetic test set",
    "nyu": "NYU-Depth v2",
}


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

# Tables 2 and 3: (metric, LaTeX label, decimals, paper figures, caption) of the edge metric tables, by number.
EDGE_TABLES = {
    2: (
        "EdgeEntropy",
        "tab:edge_entropy",
        3,
        PAPER_TABLE2,
        "Edge sharpness measure (edge entropy) on {dataset} for all methods and training data. "
        "Lower values indicate sharper edges.",
    ),
    3: (
        "EdgeComp",
        "tab:edge_completeness",
        2,
        PAPER_TABLE3,
        "Edge completeness on {dataset}: average distance in pixels from ground-truth edges to predicted edges, "
        "lower is better.",
    ),
}
