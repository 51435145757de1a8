"""Training curves read back from TensorBoard event files and drawn per run."""

import numpy as np
import pytest
from torch.utils.tensorboard import SummaryWriter

from mixdepth.cli.curves import main
from mixdepth.report.curves import RUN_COLORS, curves_figure, read_scalars, run_curves, smooth
from mixdepth.report.plots import plot_to_rgb


def log_run(run_dir, tag, points):
    writer = SummaryWriter(str(run_dir / "tensorboard"))
    for step, value in points:
        writer.add_scalar(tag, value, step)
    writer.close()


def test_smooth_is_a_trailing_moving_average():
    values = np.array([1.0, 3.0, 5.0, 7.0, 9.0])
    np.testing.assert_allclose(smooth(values, 2), [1.0, 2.0, 4.0, 6.0, 8.0])
    np.testing.assert_allclose(smooth(values, 3), [1.0, 2.0, 3.0, 5.0, 7.0])
    np.testing.assert_allclose(smooth(values, 1), values)
    with pytest.raises(ValueError, match="window"):
        smooth(values, 0)


def test_read_scalars_round_trips_what_was_logged(tmp_path):
    log_run(tmp_path / "a", "val/AbsRel", [(20, 0.5), (10, 0.7), (30, 0.4)])
    steps, values = read_scalars(tmp_path / "a")["val/AbsRel"]
    np.testing.assert_array_equal(steps, [10, 20, 30])
    np.testing.assert_allclose(values, [0.7, 0.5, 0.4], rtol=1e-6)
    with pytest.raises(FileNotFoundError, match="no TensorBoard event file"):
        read_scalars(tmp_path / "missing")


def test_run_curves_take_the_first_tag_each_run_logged(tmp_path):
    log_run(tmp_path / "baseline", "train/loss/photometric", [(0, 0.3), (10, 0.2)])
    log_run(tmp_path / "mixture", "train/loss/mu", [(0, 0.4), (10, 0.1)])
    log_run(tmp_path / "other", "val/RMSE", [(0, 1.0)])
    runs = {name: tmp_path / name for name in ("baseline", "mixture", "other")}
    curves = run_curves(runs, ["train/loss/mu", "train/loss/photometric"])
    assert set(curves) == {"baseline", "mixture"}
    np.testing.assert_allclose(curves["mixture"][1], [0.4, 0.1], rtol=1e-6)


def test_each_curve_is_drawn_in_its_colour_only_over_its_own_steps():
    long_run = (np.array([0.0, 100.0]), np.array([0.0, 1.0]))
    short_run = (np.array([0.0, 10.0]), np.array([1.0, 1.0]))
    figure = curves_figure({"long": long_run, "short": short_run}, width=400, height=300)
    image = plot_to_rgb(figure)
    assert image.shape == (300, 400, 3) and image.dtype == np.uint8
    lines = {line.get_label(): line for line in figure.axes[0].get_lines()}
    assert tuple(lines["long"].get_color()) == tuple(c / 255 for c in RUN_COLORS[0])
    assert tuple(lines["short"].get_color()) == tuple(c / 255 for c in RUN_COLORS[1])
    # The short run stops at step 10 of 100: no values (NaN, a gap) past its own last step.
    x, y = np.asarray(lines["short"].get_xdata()), np.asarray(lines["short"].get_ydata(), dtype=float)
    assert np.isfinite(y[x <= 10]).all() and np.isnan(y[x > 10]).all()
    assert np.isfinite(np.asarray(lines["long"].get_ydata(), dtype=float)).all()
    with pytest.raises(ValueError, match="at least one"):
        curves_figure({})
    with pytest.raises(ValueError, match="'bad'"):
        curves_figure({"bad": (np.array([0.0, 1.0]), np.array([1.0]))})


def test_command_line_writes_the_png_and_pdf(tmp_path, capsys):
    log_run(tmp_path / "run", "val/AbsRel", [(0, 0.5), (10, 0.3)])
    assert main([str(tmp_path / "out.png"), str(tmp_path / "run"), "--tag", "val/AbsRel"]) == 0
    assert (tmp_path / "out.png").stat().st_size > 0
    assert (tmp_path / "out.pdf").read_bytes().startswith(b"%PDF")
    assert main([str(tmp_path / "none.png"), str(tmp_path / "run"), "--tag", "val/RMSE"]) == 1
