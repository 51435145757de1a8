"""Figures (Figure 3 grid, Figure 4 row profile, side-by-side runs), the matplotlib line plot, and PLY export."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from mixdepth.cli.figures import main as figures_main
from mixdepth.config import compose_config
from mixdepth.data.synthetic import SyntheticDataset
from mixdepth.report.figures import (
    COMPONENT_COLORS,
    compare_checkpoints,
    compare_row_profiles,
    figure3_grid,
    figure4_row_profile,
    save_eval_figures,
    side_by_side_depth,
)
from mixdepth.report.plots import LineSeries, line_plot, plot_to_rgb, save_plot
from mixdepth.report.pointcloud_io import depth_to_pointcloud, read_ply, write_ply

TINY = ["encoder=convnext_atto", "data.height=64", "data.width=96", "mode=S"]


def _system_and_checkpoint(tmp_path, model: str):
    """An untrained tiny model and a checkpoint of it in mixdepth's format (no training needed for drawing)."""
    cfg = compose_config("train", [*TINY, f"model={model}"], output_dir=tmp_path)
    torch.manual_seed(0)
    system = instantiate(cfg.system).eval()
    path = tmp_path / f"{model}.ckpt"
    config = OmegaConf.to_container(cfg, resolve=True)
    torch.save({"state_dict": system.state_dict(), "mixdepth": {"config": config, "method": "x"}}, path)
    return system, path


def test_figure3_grid_layout_and_panels():
    n, h, w, gap = 3, 20, 30, 4
    images = torch.rand(n, 3, h, w)
    depth = torch.rand(n, 1, h, w) * 10 + 1
    alpha = torch.zeros(n, 1, h, w)
    alpha[1] = 0.5
    alpha[2] = 1.0
    mu = torch.rand(n, 2, h, w) + 0.1
    grid = figure3_grid(images, depth, alpha, mu, gap=gap)
    assert grid.shape == (4 * h + 3 * gap, n * w + (n - 1) * gap, 3) and grid.dtype == np.uint8
    expected_first = (images[0].permute(1, 2, 0).numpy() * 255).round()
    np.testing.assert_array_equal(grid[:h, :w], expected_first)
    alpha_row = 2 * (h + gap)
    assert (grid[alpha_row : alpha_row + h, :w] == [0, 0, 255]).all()  # alpha 0: blue
    assert (grid[alpha_row : alpha_row + h, w + gap : 2 * w + gap] == 255).all()  # 0.5: white
    assert (grid[alpha_row : alpha_row + h, 2 * (w + gap) :] == [255, 0, 0]).all()  # 1: red
    assert (grid[h : h + gap] == 255).all()  # white gaps between rows
    baseline = figure3_grid(images, depth)
    assert baseline.shape == (2 * h + gap, n * w + (n - 1) * gap, 3)
    with pytest.raises(ValueError, match="both alpha and mu"):
        figure3_grid(images, depth, alpha=alpha)
    with pytest.raises(ValueError, match="depth must be"):
        figure3_grid(images, depth[:2])


def _rgb(color) -> tuple[float, float, float]:
    return tuple(c / 255.0 for c in color)


def _marker_points(figure, color, filled: bool) -> tuple[np.ndarray, np.ndarray]:
    """x and y of the circle markers of ``color`` drawn filled (bold) or open in the figure's only axes."""
    xs, ys = [], []
    for line in figure.axes[0].get_lines():
        if line.get_marker() != "o" or tuple(line.get_color()) != _rgb(color):
            continue
        if (line.get_markerfacecolor() != "none") == filled:
            xs.append(np.asarray(line.get_xdata(), dtype=float))
            ys.append(np.asarray(line.get_ydata(), dtype=float))
    return (np.concatenate(xs), np.concatenate(ys)) if xs else (np.array([]), np.array([]))


def _line_of(figure, color):
    found = [line for line in figure.axes[0].get_lines() if line.get_linestyle() != "None"]
    return [line for line in found if tuple(line.get_color()) == _rgb(color)]


def test_figure4_profile_follows_the_models_alpha_threshold():
    h, w, row = 4, 12, 1
    mu = torch.empty(2, h, w)
    mu[0], mu[1] = 0.1, 0.05
    alpha = torch.full((h, w), 0.6)
    alpha[:, 8:] = 0.9
    # at the paper's 0.5 every column selects component 2; at 0.7 only columns 8-11 do
    paper = figure4_row_profile(mu, alpha, row, step=1)
    strict = figure4_row_profile(mu, alpha, row, step=1, threshold=0.7)
    np.testing.assert_array_equal(_marker_points(paper, COMPONENT_COLORS[1], filled=True)[0], np.arange(12))
    np.testing.assert_array_equal(_marker_points(strict, COMPONENT_COLORS[1], filled=True)[0], np.arange(8, 12))
    np.testing.assert_array_equal(_marker_points(strict, COMPONENT_COLORS[0], filled=True)[0], np.arange(8))
    # The depth-order rule: component 1 is the nearer (larger disparity), its probability 0.4 in columns 0-7 and
    # 0.1 in 8-11, so a nearer_threshold of 0.3 takes it only in columns 0-7.
    nearer = figure4_row_profile(mu, alpha, row, step=1, nearer_threshold=0.3)
    np.testing.assert_array_equal(_marker_points(nearer, COMPONENT_COLORS[0], filled=True)[0], np.arange(8))
    np.testing.assert_array_equal(_marker_points(nearer, COMPONENT_COLORS[1], filled=True)[0], np.arange(8, 12))


def test_figure4_profile_marks_the_selected_component_in_bold(tmp_path):
    h, w, row = 8, 16, 3
    mu = torch.empty(2, h, w)
    mu[0], mu[1] = 0.1, 0.05  # component 1 at 10 m, component 2 at 20 m
    alpha = torch.zeros(h, w)
    alpha[:, 10:] = 0.9  # component 1 selected in columns 0-9, component 2 in 10-15
    plot = figure4_row_profile(mu, alpha, row, step=1)
    assert plot_to_rgb(plot).shape == (420, 900, 3)
    first_x, first_y = _marker_points(plot, COMPONENT_COLORS[0], filled=True)
    second_x, second_y = _marker_points(plot, COMPONENT_COLORS[1], filled=True)
    np.testing.assert_array_equal(first_x, np.arange(10))  # bold markers follow the selection
    np.testing.assert_array_equal(second_x, np.arange(10, 16))
    np.testing.assert_allclose(first_y, 10.0, rtol=1e-6)  # each component at its depth
    np.testing.assert_allclose(second_y, 20.0, rtol=1e-6)
    # The unselected component gets open markers where the other one is bold.
    np.testing.assert_array_equal(_marker_points(plot, COMPONENT_COLORS[0], filled=False)[0], np.arange(10, 16))
    assert plot.axes[0].get_ylabel() == "depth (m)" and "bold" in plot.axes[0].get_title(loc="left")
    gt = torch.full((h, w), 15.0)
    with_gt = figure4_row_profile(mu, alpha, row, depth_gt=gt, step=1)
    assert not _line_of(plot, (0, 0, 0))
    (gt_line,) = _line_of(with_gt, (0, 0, 0))
    np.testing.assert_allclose(gt_line.get_ydata(), 15.0)
    assert [t.get_text() for t in with_gt.axes[0].get_legend().get_texts()][0] == "ground truth"
    png, pdf = save_plot(with_gt, tmp_path / "profile.png")
    assert cv2.imread(str(png)).shape == (420, 900, 3)
    assert pdf.suffix == ".pdf" and pdf.read_bytes().startswith(b"%PDF")
    with pytest.raises(ValueError, match="row must be"):
        figure4_row_profile(mu, alpha, h)


def test_compare_row_profiles_draw_each_run_at_its_depth():
    h, w, row = 6, 40, 2
    near, far = torch.full((h, w), 10.0), torch.full((h, w), 20.0)
    plot = compare_row_profiles({"baseline": near, "mixture": far}, row)
    assert plot_to_rgb(plot).shape == (420, 900, 3)
    (baseline,) = _line_of(plot, COMPONENT_COLORS[0])
    (mixture,) = _line_of(plot, COMPONENT_COLORS[1])
    np.testing.assert_allclose(baseline.get_ydata(), 10.0)
    np.testing.assert_allclose(mixture.get_ydata(), 20.0)
    assert [t.get_text() for t in plot.axes[0].get_legend().get_texts()] == ["baseline", "mixture"]
    with_gt = compare_row_profiles({"a": near, "b": far}, row, depth_gt=torch.full((h, w), 15.0))
    assert len(_line_of(with_gt, (0, 0, 0))) == 1 and not _line_of(plot, (0, 0, 0))
    with pytest.raises(ValueError, match="one size"):
        compare_row_profiles({"a": near, "b": far[:, :10]}, row)
    with pytest.raises(ValueError, match="row must be"):
        compare_row_profiles({"a": near}, h)


def test_side_by_side_shares_the_colour_scale():
    n, h, w = 2, 16, 24
    images = torch.rand(n, 3, h, w)
    depth = torch.linspace(2, 20, h * w).reshape(1, 1, h, w).repeat(n, 1, 1, 1)
    same = side_by_side_depth(images, depth, depth, labels=("a", "b"), gap=4, header=22)
    assert same.shape == (22 + n * h + (n - 1) * 4, 3 * w + 2 * 4, 3)
    body = same[22:]
    np.testing.assert_array_equal(body[:h, w + 4 : 2 * w + 4], body[:h, 2 * w + 8 :])
    # Twice as far: darker on the shared scale (per-image normalisation would make both panels identical).
    far = side_by_side_depth(images, depth, depth * 2, header=0)
    assert far[:h, 2 * w + 8 :].mean() < far[:h, w + 4 : 2 * w + 4].mean() - 20


def test_compare_checkpoints(tmp_path):
    _, mixture = _system_and_checkpoint(tmp_path, "mixture")
    _, baseline = _system_and_checkpoint(tmp_path, "baseline")
    images = torch.rand(2, 3, 40, 50)  # not the training size: each model resizes to its own
    figure = compare_checkpoints(mixture, baseline, images, labels=("ours", "baseline"))
    assert figure.shape == (22 + 2 * 40 + 4, 3 * 50 + 8, 3)


def test_save_eval_figures_writes_grid_profiles_and_point_clouds(tmp_path):
    system, _ = _system_and_checkpoint(tmp_path, "mixture")
    dataset = SyntheticDataset("val", 3, 64, 96, frame_ids=[])
    loader = torch.utils.data.DataLoader(dataset, batch_size=2)
    written = save_eval_figures(system, loader, tmp_path / "figs", num_images=3, ply=True)
    names = sorted(p.name for p in written)
    assert names == ["000_pointcloud.ply", "000_profile.pdf", "000_profile.png", "001_pointcloud.ply",
                     "001_profile.pdf", "001_profile.png", "002_pointcloud.ply", "002_profile.pdf", "002_profile.png",
                     "figure3_grid.png"]  # fmt: skip
    grid = cv2.imread(str(tmp_path / "figs" / "figure3_grid.png"))
    assert grid.shape == (4 * 64 + 3 * 4, 3 * 96 + 2 * 4, 3)
    points, colors = read_ply(tmp_path / "figs" / "000_pointcloud.ply")
    assert points.shape == (64 * 96, 3) and colors.shape == (64 * 96, 3)
    baseline, _ = _system_and_checkpoint(tmp_path, "baseline")
    written = save_eval_figures(baseline, loader, tmp_path / "base", num_images=1)
    assert [p.name for p in written] == ["figure3_grid.png"]
    assert cv2.imread(str(written[0])).shape == (2 * 64 + 4, 96, 3)


def test_line_plot_checks_inputs():
    x = np.arange(5.0)
    figure = line_plot(x, [LineSeries(np.array([1, 2, np.nan, 4, 5.0]), (255, 0, 0), "", thickness=3)], 300, 200)
    image = plot_to_rgb(figure)
    assert image.shape == (200, 300, 3) and image.dtype == np.uint8
    red = (image[..., 0] > 200) & (image[..., 1] < 60) & (image[..., 2] < 60)
    assert red.sum() > 100
    # NaN leaves a gap: no red in the columns between x = 1 and x = 3 away from the ends of the two segments.
    left, right = figure.axes[0].transData.transform([[1.0, 0.0], [3.0, 0.0]])[:, 0]
    assert not red[:, int(left) + 8 : int(right) - 8].any()
    assert red[:, : int(left)].any() and red[:, int(right) :].any()
    with pytest.raises(ValueError, match="series 0"):
        line_plot(x, [LineSeries(np.zeros(4), (0, 0, 0))])
    with pytest.raises(ValueError, match="at least 200 x 150"):
        line_plot(x, [], 100, 100)


# ------------------------------------------------------------------------------------------------------ PLY
@pytest.mark.parametrize("binary", [True, False])
def test_ply_round_trip(tmp_path, binary):
    rng = np.random.default_rng(0)
    points = (rng.normal(size=(50, 3)) * [3, 2, 20]).astype(np.float32)
    colors = rng.integers(0, 256, size=(50, 3)).astype(np.uint8)
    path = write_ply(tmp_path / "cloud.ply", points, colors, binary=binary)
    header = path.read_bytes().split(b"end_header")[0].decode()
    assert ("binary_little_endian" if binary else "ascii") in header and "element vertex 50" in header
    read_points, read_colors = read_ply(path)
    np.testing.assert_array_equal(read_points, points.astype(np.float64))
    np.testing.assert_array_equal(read_colors, colors)
    no_color, nothing = read_ply(write_ply(tmp_path / "plain.ply", points, binary=binary))
    assert nothing is None and no_color.shape == (50, 3)


def test_ply_binary_size_and_bad_inputs(tmp_path):
    path = write_ply(tmp_path / "c.ply", np.zeros((7, 3), np.float32), np.zeros((7, 3), np.uint8))
    header_len = path.read_bytes().index(b"end_header\n") + len(b"end_header\n")
    assert path.stat().st_size - header_len == 7 * (3 * 4 + 3)  # three float32 and three uchar per vertex
    with pytest.raises(ValueError, match="points must be"):
        write_ply(tmp_path / "x.ply", np.zeros((3, 2)))
    with pytest.raises(TypeError, match="uint8"):
        write_ply(tmp_path / "x.ply", np.zeros((3, 3)), np.zeros((3, 3)))
    (tmp_path / "bad.ply").write_bytes(b"hello")
    with pytest.raises(ValueError, match="not a PLY"):
        read_ply(tmp_path / "bad.ply")


def test_depth_to_pointcloud_hand_worked():
    K = np.array([[2.0, 0, 1.0], [0, 4.0, 0.5], [0, 0, 1]])
    depth = np.array([[1.0, 2.0, 0.0], [4.0, 8.0, 50.0]])
    image = np.zeros((2, 3, 3), np.uint8)
    image[1, 0] = (10, 20, 30)
    points, colors = depth_to_pointcloud(depth, K, image, max_depth=10.0)
    # Valid pixels in row-major order: (u,v) = (0,0), (1,0), (0,1), (1,1); x = (u - cx) z / fx, y = (v - cy) z / fy.
    expected = [[-0.5, -0.125, 1.0], [0.0, -0.25, 2.0], [-2.0, 0.5, 4.0], [0.0, 1.0, 8.0]]
    np.testing.assert_allclose(points, expected, atol=1e-6)
    np.testing.assert_array_equal(colors[2], [10, 20, 30])
    float_image = torch.from_numpy(image).permute(2, 0, 1).float() / 255
    _, colors_from_float = depth_to_pointcloud(torch.from_numpy(depth), K, float_image, max_depth=10.0)
    np.testing.assert_array_equal(colors_from_float, colors)
    mask = np.zeros((2, 3), bool)
    mask[0, 1] = True
    only, none = depth_to_pointcloud(depth, K, mask=mask)
    assert none is None and only.shape == (1, 3)


def test_command_line_draws_each_figure_and_names_bad_input(tmp_path, capsys):
    _, mixture = _system_and_checkpoint(tmp_path, "mixture")
    (tmp_path / "baseline_run").mkdir()
    _, baseline = _system_and_checkpoint(tmp_path / "baseline_run", "baseline")
    images = tmp_path / "images"
    images.mkdir()
    for i in range(2):
        cv2.imwrite(str(images / f"{i}.png"), np.random.default_rng(i).integers(0, 255, (40, 60, 3), dtype=np.uint8))
    common = ["--input", str(images), "--size", "64", "96"]
    assert figures_main(["grid", "--ckpt", str(mixture), *common, "-o", str(tmp_path / "grid.png")]) == 0
    assert cv2.imread(str(tmp_path / "grid.png")).shape == (4 * 64 + 3 * 4, 2 * 96 + 4, 3)
    assert figures_main(["profile", "--ckpt", str(mixture), *common, "-o", str(tmp_path / "profile.png")]) == 0
    assert cv2.imread(str(tmp_path / "profile.png")).shape == (420, 900, 3)
    assert (tmp_path / "profile.pdf").read_bytes().startswith(b"%PDF")
    compare = ["compare", "--ckpt", str(mixture), str(baseline), *common, "-o", str(tmp_path / "compare.png")]
    assert figures_main(compare) == 0
    assert cv2.imread(str(tmp_path / "compare.png")).shape[1] == 3 * 96 + 2 * 4
    capsys.readouterr()
    assert figures_main(["profile", "--ckpt", str(baseline), *common, "-o", str(tmp_path / "no.png")]) == 1
    assert "not a mixture model" in capsys.readouterr().err and not (tmp_path / "no.png").exists()
    assert figures_main(["grid", "--ckpt", str(tmp_path / "missing.ckpt"), *common, "-o", str(tmp_path / "x.png")]) == 1
    assert "missing.ckpt" in capsys.readouterr().err
