"""The research diagnostics in experiments/ compute what their docstrings say (hand-worked cases)."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import pytest
import torch

from mixdepth.core.geometry import pose_vec_to_matrix

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, EXPERIMENTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_basin_half_width_stops_at_the_first_local_maximum_on_the_nearer_side():
    basin = _script("stereo_cost_basin").basin_half_width
    hypotheses = torch.arange(0.0, 10.5, 0.5)
    bumped = (hypotheses - 5).abs()
    bumped = torch.where(hypotheses > 7, 2 - (hypotheses - 7), bumped)  # a local maximum at 7: 2 px to the right
    plain = (hypotheses - 3).abs()  # rises to both ends: 3 px to the left end, 7 to the right one
    cost = torch.stack([bumped, plain], dim=1)
    widths = basin(cost, hypotheses, torch.tensor([5.0, 3.0]))
    torch.testing.assert_close(widths, torch.tensor([2.0, 3.0]))


def test_shift_right_image_samples_at_x_minus_d():
    shift = _script("stereo_cost_basin").shift_right_image
    right = torch.arange(10.0).expand(1, 3, 4, 10).clone()  # value = column index
    shifted = shift(right, 2.5)
    torch.testing.assert_close(shifted[0, 0, 0, 3:], torch.arange(3.0, 10.0) - 2.5)


@pytest.mark.parametrize("factor", [0.0, 0.5, 2.0])
def test_with_yaw_scales_only_the_yaw(factor):
    pose = _script("pose_signal")
    yaw, pitch = math.radians(1.5), math.radians(0.3)
    f64 = {"dtype": torch.float64}
    rotation_y = pose_vec_to_matrix(torch.tensor([[0.0, yaw, 0.0]], **f64), torch.zeros(1, 3, **f64))[0]
    rotation_x = pose_vec_to_matrix(torch.tensor([[pitch, 0.0, 0.0]], **f64), torch.tensor([[0.1, 0.0, 0.8]], **f64))[0]
    T = rotation_y @ rotation_x
    out = pose.with_yaw(T, factor, lateral=0.2)
    assert math.isclose(pose.yaw_of(out[:3, :3]), factor * pose.yaw_of(T[:3, :3]), abs_tol=1e-9)
    # What is left after removing the yaw is the pitch, unchanged.
    unyawed = pose.with_yaw(out, 0.0)[:3, :3]
    torch.testing.assert_close(unyawed, rotation_x[:3, :3], atol=1e-9, rtol=0)
    torch.testing.assert_close(out[:3, 3], T[:3, 3] + torch.tensor([0.2, 0.0, 0.0], dtype=torch.float64))


def test_pose_only_fit_ignores_a_constant_offset():
    """The slope of the predicted on the true yaw has an intercept: a constant prediction scores 0, not its sign."""
    fit = _script("pose_only").fit_with_intercept
    truth = torch.tensor([0.02, -0.01, 0.03, -0.02, 0.01])
    slope, correlation = fit(torch.full_like(truth, 0.05) + 1e-12 * truth, truth)
    assert abs(float(slope)) < 1e-6
    slope, correlation = fit(0.5 * truth + 0.01, truth)
    assert float(slope) == pytest.approx(0.5) and float(correlation) == pytest.approx(1.0)
    slope, correlation = fit(-2.0 * truth, truth)
    assert float(slope) == pytest.approx(-2.0) and float(correlation) == pytest.approx(-1.0)


def test_other_side_counts_a_near_pixel_given_the_background_and_a_far_pixel_given_the_foreground():
    other_side = _script("boundary_breakdown")._other_side
    fg, bg = torch.full((4,), 5.0), torch.full((4,), 25.0)  # gap 20 m, flying margin 2 m
    depth = torch.tensor([24.0, 22.0, 6.0, 8.0])  # at the background, flying, at the foreground, flying
    mask = torch.ones(4, dtype=torch.bool)
    assert other_side(depth, mask, fg, bg, near=True).tolist() == [True, False, False, False]
    assert other_side(depth, mask, fg, bg, near=False).tolist() == [False, False, True, False]
    assert not other_side(depth, torch.zeros(4, dtype=torch.bool), fg, bg, near=True).any()
    # Per pixel: the first two on the near side, the last two on the far side.
    per_pixel = torch.tensor([True, True, False, False])
    assert other_side(depth, mask, fg, bg, near=per_pixel).tolist() == [True, False, True, False]
    # The margin is 10 % of the gap, inclusive: 23 m and 7 m are at it, 22.9 m and 7.1 m just inside the gap.
    edge = torch.tensor([23.0, 22.9, 7.0, 7.1])
    assert other_side(edge, mask, fg, bg, near=per_pixel).tolist() == [True, False, True, False]
    # Own side, flying and other side split every discontinuity pixel exactly once.
    flying = _script("boundary_breakdown")._flying(edge, mask, fg, bg)
    other = other_side(edge, mask, fg, bg, near=per_pixel)
    assert not (flying & other).any() and flying.tolist() == [False, True, False, True]


def test_breakdown_away_from_objects_separates_the_choice_from_the_components(monkeypatch):
    """A 12x12 scene: an object at 5 m in columns 0-3, a wall at 20 m and from column 9 on at 40 m (a structure step).
    Away from the object (columns 5-11) component 1 is the truth and component 2 is 50 % too far; the selection takes
    component 2 in the top six rows. Hand-worked: oracle and component 1 0 %, component 2 50 %, selected 25 %, every
    pixel decisive, half of them wrong."""
    breakdown_script = _script("boundary_breakdown")
    gt = torch.full((12, 12), 20.0)
    gt[:, :4] = 5.0
    gt[:, 9:] = 40.0
    box = torch.zeros(12, 12, dtype=torch.bool)
    box[:, :4] = True
    components = torch.stack([gt.clone(), 1.5 * gt])
    pred = gt.clone()
    pred[:6] = components[1, :6]

    class Scored:
        dataset = [None]

        def __init__(self, run, checkpoint):
            pass

        def scored_components(self, index):
            return {"gt": gt, "pred": pred, "valid": torch.ones_like(box), "components": components, "alpha": None}

    monkeypatch.setattr(breakdown_script, "ScoredRun", Scored)
    monkeypatch.setattr(breakdown_script, "object_mask", lambda dataset, index: box)
    result = breakdown_script.breakdown(Path("unused"), "best")
    assert result["AbsRel_away_from_objects"] == pytest.approx(25.0)
    assert result["AbsRel_away_from_objects_oracle"] == pytest.approx(0.0)
    assert result["AbsRel_away_from_objects_component1"] == pytest.approx(0.0)
    assert result["AbsRel_away_from_objects_component2"] == pytest.approx(50.0)
    assert result["away_from_objects_decisive_share"] == pytest.approx(100.0)
    assert result["away_from_objects_decisive_wrong_choice"] == pytest.approx(50.0)


# Four pixels of the selection diagnoses: components 10/20 m at two decisive pixels (the truth 10 m, then 20 m), two
# that agree within 10 % (not decisive), and 30/15 m at a decisive pixel without a hint match (the truth 15 m).
FOUR_COMPONENTS = torch.tensor([[10.0, 10.0, 10.0, 30.0], [20.0, 20.0, 10.5, 15.0]]).view(2, 1, 4)
FOUR_GT = torch.tensor([[10.0, 20.0, 10.0, 15.0]])
FOUR_MATCHED = torch.tensor([[True, True, True, False]])
EVERYWHERE = torch.ones(1, 4, dtype=torch.bool)


def _selection_diagnosis(monkeypatch):
    monkeypatch.syspath_prepend(str(EXPERIMENTS))  # selection_diagnosis imports boundary_breakdown and others
    return _script("selection_diagnosis")


def test_choice_counts_by_hand(monkeypatch):
    """Four pixels: two decisive with a hint that is right at both but which alpha contradicts at both, one whose
    components agree within 10 %, one decisive without a hint match, where alpha is right."""
    diagnosis = _selection_diagnosis(monkeypatch)
    hint = torch.tensor([[11.0, 18.0, 10.0, 16.0]])
    alpha = torch.tensor([[0.7, 0.2, 0.5, 0.9]])
    counts = diagnosis.choice_counts(FOUR_COMPONENTS, alpha, FOUR_GT, hint, FOUR_MATCHED, EVERYWHERE)
    assert counts == {"decisive": 3, "matched": 2, "target_right": 2, "alpha_right": 1, "alpha_learnt": 0,
                      "first_nearer": 2, "truth_nearer": 2, "alpha_nearer": 2}  # fmt: skip
    shares = diagnosis.shares(counts)
    assert shares["target_right"] == pytest.approx(100.0) and shares["alpha_right"] == pytest.approx(100 / 3)
    region = torch.tensor([[False, True, True, True]])
    assert diagnosis.choice_counts(FOUR_COMPONENTS, alpha, FOUR_GT, hint, FOUR_MATCHED, region)["decisive"] == 2


def test_weight_counts_by_hand(monkeypatch):
    """The photometric target's choice on four pixels: decisive with w wrong where the hint is right, decisive with
    w right where the hint is wrong, components within 10 % (not counted), decisive and unmatched with w right but
    undecided (w_2 = 0.7)."""
    diagnosis = _selection_diagnosis(monkeypatch)
    hint = torch.tensor([[11.0, 11.0, 10.0, 16.0]])
    w2 = torch.tensor([[0.9, 0.9, 0.5, 0.7]])
    counts = diagnosis.weight_counts(FOUR_COMPONENTS, w2, FOUR_GT, hint, FOUR_MATCHED, EVERYWHERE)
    assert counts == {"decisive": 3, "w_right": 2, "w_decided": 2, "w_decided_right": 1, "target_wrong": 1,
                      "w_right_target_wrong": 1, "matched": 2, "deferred_right": 1}  # fmt: skip
    shares = diagnosis.weight_shares(counts)
    assert shares["w_right"] == pytest.approx(200 / 3) and shares["w_decided_right"] == pytest.approx(50.0)
    assert shares["w_right_target_wrong"] == pytest.approx(100.0) and shares["deferred_right"] == pytest.approx(50.0)
    # w undecided at the first pixel: the deferred target keeps the hint's right choice there.
    undecided = torch.tensor([[0.7, 0.9, 0.5, 0.7]])
    counts = diagnosis.weight_counts(FOUR_COMPONENTS, undecided, FOUR_GT, hint, FOUR_MATCHED, EVERYWHERE)
    assert counts["deferred_right"] == 2
    region = torch.tensor([[True, False, True, True]])
    assert diagnosis.weight_counts(FOUR_COMPONENTS, w2, FOUR_GT, hint, FOUR_MATCHED, region)["target_wrong"] == 0


def test_rescue_counts_by_hand(monkeypatch):
    """Where the first source set's w takes the component farther from the truth, how often the other set's takes
    the nearer: four pixels, the first set wrong at the two decisive matched ones, the other right at one of them;
    the third pixel is not decisive, the fourth decisive with both sets right."""
    diagnosis = _selection_diagnosis(monkeypatch)
    w2_first = torch.tensor([[0.9, 0.1, 0.9, 0.9]])  # truth: component 1, 2, (either), 2
    w2_other = torch.tensor([[0.2, 0.4, 0.1, 0.6]])
    counts = diagnosis.rescue_counts(FOUR_COMPONENTS, w2_first, w2_other, FOUR_GT, EVERYWHERE)
    assert counts == {"decisive": 3, "first_wrong": 2, "right_first_wrong": 1}
    assert diagnosis.rescue_counts(FOUR_COMPONENTS, w2_first, w2_first, FOUR_GT, EVERYWHERE)["right_first_wrong"] == 0


def test_selection_diagnosis_reads_the_temporal_neighbours_at_their_true_poses(monkeypatch, single_thread):
    """The loss's w with only the temporal neighbours as sources prefers the true disparity over one at twice the
    depth on most pixels; with the two neighbours' poses swapped it does so far less often (the poses matter)."""
    from hydra.utils import instantiate

    from mixdepth.config import compose_config
    from mixdepth.data.synthetic import SyntheticDataset

    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    diagnosis, true_depth_weights = _selection_diagnosis(monkeypatch), _script("true_depth_weights")
    overrides = ["experiment=synthetic_repro", "model=mixture", "mode=S"]
    system = instantiate(compose_config("train", overrides).system)
    sample = SyntheticDataset("val", 1, 64, 320, frame_ids=("-1", "1", "s"))[0]
    disparity = 1.0 / sample["depth_gt"][None]
    outputs = [true_depth_weights.raw_for(system.method, torch.cat([disparity, 0.5 * disparity], dim=1))]
    truth_preferred = float((diagnosis._loss_weights(system, outputs, sample, ("-1", "1")) < 0.5).float().mean())
    poses = sample["poses_gt"]
    sample["poses_gt"] = {"-1": poses["1"], "1": poses["-1"]}
    swapped = float((diagnosis._loss_weights(system, outputs, sample, ("-1", "1")) < 0.5).float().mean())
    assert truth_preferred > 0.6 and truth_preferred > swapped + 0.2, (truth_preferred, swapped)


def test_selection_diagnosis_reads_the_neighbours_at_the_runs_own_poses(monkeypatch, single_thread):
    """``poses="learned"`` warps with the system's own transforms: with the oracle pose those are the true ones (the
    same w to the bit), with an untrained pose network (near-zero motion) w prefers the true disparity far less."""
    from hydra.utils import instantiate

    from mixdepth.config import compose_config
    from mixdepth.data.synthetic import SyntheticDataset

    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    diagnosis, true_depth_weights = _selection_diagnosis(monkeypatch), _script("true_depth_weights")
    torch.manual_seed(0)
    system = instantiate(compose_config("train", ["experiment=synthetic_repro", "model=mixture", "mode=MS"]).system)
    system.eval()
    sample = SyntheticDataset("val", 1, 64, 320, frame_ids=("-1", "1", "s"))[0]
    disparity = 1.0 / sample["depth_gt"][None]
    outputs = [true_depth_weights.raw_for(system.method, torch.cat([disparity, 0.5 * disparity], dim=1))]

    def weights(poses: str) -> torch.Tensor:
        torch.manual_seed(1)  # the automask's tie-breaking noise (IDENTITY_NOISE) the same in every reading
        with torch.no_grad():
            return diagnosis._loss_weights(system, outputs, sample, ("-1", "1"), poses)

    at_true, untrained = weights("true"), weights("learned")
    system.oracle_pose = True
    at_oracle = weights("learned")
    torch.testing.assert_close(at_oracle, at_true, rtol=0, atol=0)
    truth_preferred, untrained_preferred = (float((w < 0.5).float().mean()) for w in (at_true, untrained))
    assert truth_preferred > untrained_preferred + 0.2, (truth_preferred, untrained_preferred)


def test_selection_diagnosis_refuses_learned_poses_without_a_pose_network(tmp_path, monkeypatch):
    diagnosis = _selection_diagnosis(monkeypatch)

    class Scored:
        def __init__(self, run):
            self.system = type("System", (), {"pose_net": None, "source_ids": ("s",), "method": None})()

    monkeypatch.setattr(diagnosis, "ScoredRun", Scored)
    with pytest.raises(ValueError, match=r"--poses learned needs .* temporal sources \['-1', '1'\]"):
        diagnosis.diagnose(tmp_path, 1, source_sets=(("s",), ("-1", "1")), poses="learned")


def test_alpha_truth_fit_teaches_the_component_nearer_the_ground_truth():
    truth_fit = _script("alpha_truth_fit")
    # Three pixels: GT 10 m (component 1 at 10 m is nearer), GT 20 m (component 2), no GT (the given targets stay).
    mu = 1.0 / torch.tensor([[10.0, 10.0, 10.0], [20.0, 20.0, 20.0]]).view(1, 2, 1, 3)
    depth_gt = torch.tensor([10.0, 20.0, 0.0]).view(1, 1, 1, 3)
    given = torch.full_like(mu, 0.5)
    truth_fit._batch_truth["depth_gt"] = depth_gt
    try:
        targets = truth_fit.truth_alpha_targets(mu, None, given)
    finally:
        truth_fit._batch_truth.clear()
    torch.testing.assert_close(targets[0, :, 0], torch.tensor([[1.0, 0.0, 0.5], [0.0, 1.0, 0.5]]))
    with pytest.raises(ValueError, match="loss_resolution"):
        truth_fit._batch_truth["depth_gt"] = torch.ones(1, 1, 2, 6)
        truth_fit.truth_alpha_targets(mu, None, given)


def test_sides_pool_the_four_sides_once_and_match_flying_points(monkeypatch):
    """A 12x12 scene: an object at 5 m on the left (columns 0-3), a wall at 25 m elsewhere, and a structure step
    (25 m -> 50 m) at column 8. The pooled row must count each discontinuity pixel once and agree with the metric."""
    from mixdepth.evaluation.metrics.flying_points import flying_points

    monkeypatch.syspath_prepend(str(EXPERIMENTS))  # boundary_sides imports boundary_breakdown
    sides = _script("boundary_sides")
    gt = torch.full((12, 12), 25.0)
    gt[:, :4] = 5.0
    gt[:, 8:] = 50.0
    box = torch.zeros(12, 12, dtype=torch.bool)
    box[:, :4] = True
    pred = gt.clone()
    pred[:, 3] = 15.0  # flying at the object's near side
    pred[:, 4] = 5.0  # the wall next to the object given the object's depth: the other side
    pred[:, 8] = 37.0  # flying at the structure step's far side

    class Scored:
        dataset = [None]

        def scored_components(self, index):
            return {"gt": gt, "pred": pred, "valid": torch.ones_like(box), "components": None, "alpha": None}

    monkeypatch.setattr(sides, "object_mask", lambda dataset, index: box)
    rows = sides.test_split_sides(Scored())
    assert rows["all"]["pixels"] == sum(rows[side]["pixels"] for side in sides.SIDES) > 0
    assert rows["all"]["selected flying %"] == pytest.approx(flying_points(pred, gt), abs=1e-3)
    assert rows["object near"]["selected flying %"] == 100.0
    assert rows["object far"]["selected on the other side %"] == 100.0
    assert rows["structure far"]["selected flying %"] == 100.0
    assert rows["structure near"]["selected on its own side %"] == 100.0
    # Every object boundary here has its foreground at 5 m: all of them in the "< 10 m" row, none in the other.
    near_objects, far_objects = (rows[name] for name in sides.BY_OBJECT_DEPTH)
    assert near_objects["pixels"] == rows["object near"]["pixels"] + rows["object far"]["pixels"]
    assert far_objects["pixels"] == 0


def test_sides_count_the_flying_pixels_whose_own_side_lies_within_each_radius(monkeypatch):
    """A 12x12 structure step, 25 m (columns 0-5) -> 50 m (columns 6-11), whose far side is given an in-between
    37 m two columns wide (6-7; column 7 is no discontinuity pixel): the flying far side (column 6) first finds the
    background at column 8, two pixels away; the near side (column 5) is not flying and counts for no radius."""
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    sides = _script("boundary_sides")
    gt = torch.full((12, 12), 25.0)
    gt[:, 6:] = 50.0
    pred = gt.clone()
    pred[:, 6:8] = 37.0

    class Scored:
        dataset = [None]

        def scored_components(self, index):
            return {"gt": gt, "pred": pred, "valid": torch.ones_like(gt, dtype=torch.bool), "components": None}

    monkeypatch.setattr(sides, "object_mask", lambda dataset, index: torch.zeros(12, 12, dtype=torch.bool))
    rows = sides.test_split_sides(Scored())
    far, near = rows["structure far"], rows["structure near"]
    assert far["selected flying %"] == 100.0 and near["selected flying %"] == 0.0
    assert [far[f"flying, own side within {r} px %"] for r in sides.REACH_RADII] == [0.0, 100.0, 100.0]
    assert all(near[f"flying, own side within {r} px %"] == 0.0 for r in sides.REACH_RADII)
    # Near-side pixels look for the foreground's depth or nearer: a 20 m pixel two columns left of column 5.
    near_map = torch.ones(12, 12, dtype=torch.bool)
    fg, bg = torch.full((12, 12), 25.0, dtype=torch.float64), torch.full((12, 12), 50.0, dtype=torch.float64)
    depth = torch.full((12, 12), 37.0)
    depth[:, 3] = 20.0
    within = sides.own_side_within(depth, near_map, fg, bg, 2)
    assert within[:, 1:6].all() and not within[:, 6:].any() and not within[:, 0].any()
    with pytest.raises(ValueError, match="radius"):
        sides.own_side_within(depth, near_map, fg, bg, 0)


def test_sides_split_each_kind_by_the_edges_direction(monkeypatch):
    """A 12x12 scene: a box (5 m) whose top edge runs along the rows (rows 0-5, columns 0-5) and whose right edge
    runs across them, in front of a 25 m wall with a 50 m roof line (rows 9-11) along the rows. Each discontinuity
    pixel must land in exactly one direction row of its kind, the roof line's all in "along", and the box's right
    edge's in "across"."""
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    sides = _script("boundary_sides")
    gt = torch.full((12, 12), 25.0)
    gt[9:, :] = 50.0
    gt[:6, :6] = 5.0
    box = torch.zeros(12, 12, dtype=torch.bool)
    box[:6, :6] = True
    valid = torch.ones_like(box)
    pred = gt.clone()

    class Scored:
        dataset = [None]

        def scored_components(self, index):
            return {"gt": gt, "pred": pred, "valid": valid, "components": None, "alpha": None}

    monkeypatch.setattr(sides, "object_mask", lambda dataset, index: box)
    rows = sides.test_split_sides(Scored())
    along_object, across_object, along_structure, across_structure = (rows[n]["pixels"] for n in sides.BY_ORIENTATION)
    objects = rows["object near"]["pixels"] + rows["object far"]["pixels"]
    structures = rows["structure near"]["pixels"] + rows["structure far"]["pixels"]
    assert along_object + across_object == objects > 0
    assert along_structure == structures > 0 and across_structure == 0  # the roof line only
    # The box's right edge (columns 5-6, rows 0-4 away from its corner) runs across the rows.
    along = sides.edge_along_rows(gt, valid)
    assert not along[:5, 5:7].any() and along[5:7, :5].all() and along[8:10, :].all()


def test_depth_fit_loss_is_the_mean_over_scales_of_the_log_disparity_error_at_valid_pixels():
    from types import SimpleNamespace

    from mixdepth.methods.baseline import BaselineMethod

    supervised_losses = _script("depth_fit").supervised_losses
    method = BaselineMethod()
    gt = torch.full((1, 1, 4, 8), 10.0)
    gt[..., 0, :] = 0.0  # invalid: must not count
    gt[..., 1, :] = 20.0
    fine, coarse = torch.zeros(1, 1, 4, 8), torch.full((1, 1, 2, 4), 0.7)  # constant maps: upsampling is exact
    system = SimpleNamespace(method=method, depth_net=lambda image: [fine, coarse])
    losses = supervised_losses(system, {"depth_gt": gt, "inputs": {"0": torch.zeros(1, 3, 4, 8)}})
    by_hand = []
    for raw in (fine, coarse):
        depth = 1.0 / method.decode(raw).flatten()[0]
        # Valid rows: one at 20 m, two at 10 m (8 pixels each).
        by_hand.append((abs(math.log(20.0 / depth)) + 2 * abs(math.log(10.0 / depth))) / 3)
    assert math.isclose(float(losses["loss"]), sum(by_hand) / 2, rel_tol=1e-5)
    assert math.isclose(float(losses["loss/supervised_finest"]), by_hand[0], rel_tol=1e-5)
    with pytest.raises(ValueError, match="model=baseline or model=mixture"):
        supervised_losses(SimpleNamespace(method=object(), depth_net=None), {"depth_gt": gt})


def test_depth_fit_mixture_loss_trains_the_nearer_component_and_teaches_alpha_which_one_it_is():
    from types import SimpleNamespace

    from mixdepth.core.distribution import VarianceModel
    from mixdepth.methods.mixture import MixtureMethod

    script = _script("depth_fit")
    method = MixtureMethod(VarianceModel())
    gt = torch.full((1, 1, 2, 4), 10.0)
    gt[..., :, 2:] = 40.0  # the right half is far
    raw = torch.zeros(1, 5, 2, 4)
    raw[:, 0], raw[:, 1], raw[:, 4] = 0.5, -1.5, 1.0  # component 1 nearer than component 2, alpha = sigmoid(1)
    system = SimpleNamespace(method=method, depth_net=lambda image: [raw])
    losses = script.supervised_losses(system, {"depth_gt": gt, "inputs": {"0": torch.zeros(1, 3, 2, 4)}})
    depth1, depth2 = (1.0 / float(d) for d in method.decode(raw).mu[0, :, 0, 0])
    assert depth1 < depth2
    share = script.LOSER_SHARE
    loss_mu, bce = 0.0, 0.0
    alpha = 1 / (1 + math.exp(-1.0))
    for target in (10.0, 40.0):  # half of the pixels each
        e1, e2 = abs(math.log(target / depth1)), abs(math.log(target / depth2))
        loss_mu += ((1 - share) * min(e1, e2) + share * (e1 + e2) / 2) / 2
        bce += -(math.log(alpha) if e2 < e1 else math.log(1 - alpha)) / 2
    assert math.isclose(float(losses["loss/supervised"]), loss_mu, rel_tol=1e-5)
    assert math.isclose(float(losses["loss/alpha"]), bce, rel_tol=1e-5)
    assert math.isclose(float(losses["loss"]), loss_mu + method.alpha_weight * bce, rel_tol=1e-5)
    # Which component wins depends on the half: the test must have one pixel set of each.
    assert 0.0 < float(losses["stats/second_wins"]) < 1.0


def test_flying_reference_degrades_a_step_as_its_docstring_says(monkeypatch):
    from mixdepth.evaluation.metrics.flying_points import flying_points_counts

    monkeypatch.syspath_prepend(str(EXPERIMENTS))  # flying_reference imports boundary_breakdown

    gt = torch.full((4, 8), 10.0)
    gt[:, 4:] = 20.0  # discontinuity pixels: columns 3 and 4 of the two inner rows (a full 3x3 window)
    maps = _script("flying_reference").degraded(gt)
    # Box blur of the disparity at column 3: (0.1 + 0.1 + 0.05) / 3 -> 12 m; at column 4 -> 15 m: both fly.
    torch.testing.assert_close(maps["3x3 box blur"][:, 3:5], torch.tensor([[12.0, 15.0]]).expand(4, 2))
    assert flying_points_counts(maps["3x3 box blur"], gt) == (4, 4)
    # The sharp step one pixel off: column 4 takes the foreground's depth, nothing flies.
    torch.testing.assert_close(maps["1 px shift"][:, 4], torch.full((4,), 10.0))
    assert flying_points_counts(maps["1 px shift"], gt) == (0, 4)
    # A fifth of the box blur in the disparity: background side 1 / (0.8 * 0.05 + 0.2 / 15) = 18.75 m, below
    # 20 - 1 m, flies; the foreground side 1 / (0.8 * 0.1 + 0.2 / 12) = 10.34 m, below 10 + 1 m, does not.
    leak = maps["20% of the box blur in the disparity"]
    torch.testing.assert_close(leak[:, 3:5], torch.tensor([[1 / (0.08 + 0.2 / 12), 18.75]]).expand(4, 2))
    counts = _script("flying_reference").side_counts(leak, gt)
    assert counts == {"foreground side": (0, 2), "background side": (2, 2), "both": flying_points_counts(leak, gt)}


def test_overfit_fit_places_each_side_of_a_step_in_its_gap_interval(monkeypatch):
    monkeypatch.syspath_prepend(str(EXPERIMENTS))  # overfit_fit imports boundary_breakdown and depth_fit
    gap_positions = _script("overfit_fit").gap_positions
    gt = torch.full((1, 1, 4, 8), 10.0)
    gt[..., 4:] = 20.0  # discontinuity pixels: column 3 (foreground side) and 4 (background side), rows 1-2
    pred = gt.clone()
    pred[..., 3] = 10.5  # t = 0.05: within the margin of the foreground
    pred[..., 4] = 17.0  # t = 0.7: flying, nearer the background
    shares = gap_positions(pred, gt)
    assert shares == {"foreground side": [100.0, 0.0, 0.0, 0.0], "background side": [0.0, 0.0, 100.0, 0.0]}
    pred[..., 4] = 25.0  # beyond the background: clipped to t = 1, the last interval
    assert gap_positions(pred, gt)["background side"] == [0.0, 0.0, 0.0, 100.0]


def test_train_test_flying_scores_the_runs_own_scenes_and_refuses_other_data(monkeypatch, tmp_path):
    from omegaconf import OmegaConf

    from mixdepth.data.synthetic import SyntheticDataset

    monkeypatch.syspath_prepend(str(EXPERIMENTS))  # train_test_flying imports overfit_fit
    split_images = _script("train_test_flying").split_images
    with pytest.raises(FileNotFoundError, match="config.yaml"):
        split_images(tmp_path, "train", 1)
    train = {"_target_": "mixdepth.data.synthetic.SyntheticDataset", "seed": 7}
    OmegaConf.save({"data": {"height": 32, "width": 64, "datamodule": {"train": train}}}, tmp_path / "config.yaml")
    images, depth, visibility = split_images(tmp_path, "train", 1)
    assert images.shape == (1, 3, 32, 64) and depth.shape == (1, 1, 32, 64) and visibility.shape == (1, 32, 64)
    assert (visibility[0, :, 0] == 2).all()  # the right partner does not see the left border
    torch.testing.assert_close(depth[0], SyntheticDataset("train", 1, 32, 64, ("s",), seed=7)[0]["depth_gt"])
    assert not torch.equal(depth[0], SyntheticDataset("train", 1, 32, 64, ("s",), seed=0)[0]["depth_gt"])
    train["_target_"] = "mixdepth.data.kitti.KittiDataset"
    OmegaConf.save({"data": {"height": 32, "width": 64, "datamodule": {"train": train}}}, tmp_path / "config.yaml")
    with pytest.raises(ValueError, match="not trained on synthetic data"):
        split_images(tmp_path, "train", 1)


def test_overfit_fit_self_supervised_loss_is_the_methods_own_and_never_reads_the_ground_truth(monkeypatch):
    from hydra.utils import instantiate

    from mixdepth.config import compose_config

    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    overfit_fit = _script("overfit_fit")
    overrides = ["experiment=synthetic_repro", "model=mixture", "mode=S", "data.height=64", "data.width=64"]
    cfg = compose_config("train", overrides)
    batch = overfit_fit.fit_batch(cfg, 2, "self")
    assert sorted(batch["frames"]) == ["0", "s"] and batch["T_stereo"].shape == (2, 4, 4)
    assert torch.equal(batch["inputs"]["0"], batch["frames"]["0"])  # no colour augmentation
    torch.manual_seed(0)
    system = instantiate(cfg.system)
    loss = overfit_fit.training_loss(system, batch, "self")
    torch.testing.assert_close(loss, system.compute_losses(batch)["loss"])
    poisoned = {**batch, "depth_gt": torch.full_like(batch["depth_gt"], float("nan"))}
    torch.testing.assert_close(overfit_fit.training_loss(system, poisoned, "self"), loss)
    assert torch.isnan(overfit_fit.training_loss(system, poisoned, "gt"))  # the supervised loss does read it
    with pytest.raises(ValueError, match="'gt' or 'self'"):
        overfit_fit.training_loss(system, batch, "photometric")


def test_partner_visibility_hides_the_strip_a_nearer_object_covers_in_the_stereo_partner(monkeypatch):
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    overfit_fit = _script("overfit_fit")
    # fx = 1, partner 1 m to the right: a pixel lands at u - 1 / depth. Background at 1 m moves 1 px, an object
    # at 0.25 m in columns 5-7 moves 4 px and lands on 1..3, covering the background of columns 2-4 (its
    # disparity minus the background's: 3 px); column 0 lands at -1, outside the partner's image.
    depth = torch.ones(2, 10)
    depth[:, 5:8] = 0.25
    K = torch.eye(3)
    right = torch.eye(4)
    right[0, 3] = -1.0
    seen, hidden, out = overfit_fit.SEEN, overfit_fit.HIDDEN, overfit_fit.OUT_OF_VIEW
    expected = torch.tensor([out, seen, hidden, hidden, hidden, seen, seen, seen, seen, seen]).expand(2, 10)
    assert torch.equal(overfit_fit.partner_visibility(depth, K, right), expected)
    left = right.clone()
    left[0, 3] = 1.0  # the mirrored scene seen with a partner on the left
    assert torch.equal(overfit_fit.partner_visibility(depth.flip(-1), K, left), expected.flip(-1))
    rotated = right.clone()
    rotated[:3, :3] = pose_vec_to_matrix(torch.tensor([[0.0, 0.1, 0.0]]), torch.zeros(1, 3))[0, :3, :3]
    with pytest.raises(ValueError, match="rectified"):
        overfit_fit.partner_visibility(depth, K, rotated)

    # The gap table splits the background side by these classes.
    gt = torch.full((1, 1, 4, 8), 10.0)
    gt[..., 4:] = 20.0  # background-side discontinuity pixels: column 4, rows 1-2
    pred = gt.clone()
    pred[..., 1, 4] = 17.0  # t = 0.7
    visibility = torch.zeros(1, 4, 8, dtype=torch.long)
    visibility[0, 1, 4] = hidden
    shares = overfit_fit.gap_positions(pred, gt, visibility)
    assert shares["background side"] == [0.0, 0.0, 50.0, 50.0]
    assert shares[overfit_fit.BACKGROUND_ROWS[hidden]] == [0.0, 0.0, 100.0, 0.0]
    assert shares[overfit_fit.BACKGROUND_ROWS[seen]] == [0.0, 0.0, 0.0, 100.0]
    assert shares[overfit_fit.BACKGROUND_ROWS[out]] == [0.0, 0.0, 0.0, 0.0]
    split = overfit_fit.background_visibility_shares(gt, visibility)
    assert split == {
        overfit_fit.BACKGROUND_ROWS[seen]: 50.0,
        overfit_fit.BACKGROUND_ROWS[hidden]: 50.0,
        overfit_fit.BACKGROUND_ROWS[out]: 0.0,
    }


def test_true_depth_weights_raw_output_decodes_to_the_given_disparities(monkeypatch):
    from hydra.utils import instantiate

    from mixdepth.config import compose_config

    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    true_depth_weights = _script("true_depth_weights")
    overrides = ["experiment=synthetic_repro", "model=mixture", "mode=S", "model.init_spread=2.236"]
    method = instantiate(compose_config("train", overrides).system).method
    depth = torch.tensor([4.0, 10.0, 30.0, 70.0]).view(1, 1, 1, 4).expand(2, 2, 3, 4).clone()
    depth[:, 1] *= 1.5  # the two components differ; init_spread gives them different logit offsets
    params = method.decode(true_depth_weights.raw_for(method, 1.0 / depth))
    torch.testing.assert_close(params.mu, 1.0 / depth)
    torch.testing.assert_close(params.alpha, torch.full_like(params.alpha, 0.5))
    floor = math.exp(method.variance.min_log_var)
    assert float(params.var.max()) < 1.01 * floor  # held at the variance model's floor
    with pytest.raises(ValueError, match="output range"):
        true_depth_weights.raw_for(method, torch.full((1, 2, 1, 1), 1.0 / (0.9 * method.min_depth)))


def test_overfit_fit_component_roles_name_the_farther_component_and_whether_selection_and_w_pick_it(monkeypatch):
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    overfit_fit = _script("overfit_fit")
    gt = torch.full((1, 1, 4, 8), 10.0)
    gt[..., 4:] = 20.0  # foreground side: column 3, background side: column 4, rows 1-2
    components = gt.expand(1, 2, 4, 8).clone()
    components[0, 0, :, 4] = 10.0  # background side: component 1 carries the foreground (t = 0) ...
    components[0, 1, :, 3] = 16.0  # ... foreground side: component 2 flies at t = 0.6
    selected = torch.zeros(1, 4, 8, dtype=torch.long)
    selected[0, 1, 4] = 1  # background side, row 1: the background component selected; row 2: the foreground one
    w2 = torch.full((1, 4, 8), 0.2)
    w2[0, :, 4] = 0.9  # the loss favours the background component on the whole background side
    visibility = torch.zeros(1, 4, 8, dtype=torch.long)
    visibility[0, 2, 4] = overfit_fit.HIDDEN
    roles = overfit_fit.component_roles(components, selected, w2, gt, visibility)
    # the last two columns: "farther selected" and "w favours farther" where the background is held (nowhere: 0)
    assert roles["foreground side"] == [0.0, 100.0, 0.0, 0.0, 100.0, 0.0, 0.0]
    assert roles["background side"] == [100.0, 100.0, 50.0, 100.0, 50.0, 50.0, 100.0]
    assert roles[overfit_fit.BACKGROUND_ROWS[overfit_fit.SEEN]] == [100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0]
    assert roles[overfit_fit.BACKGROUND_ROWS[overfit_fit.HIDDEN]] == [100.0, 100.0, 0.0, 100.0, 0.0, 0.0, 100.0]
    assert roles["background side pixels"] == [2.0] and roles[
        overfit_fit.BACKGROUND_ROWS[overfit_fit.HIDDEN] + " pixels"
    ] == [1.0]
    # "farther" is a role, not an index: swapping the components (and what selects and weighs them) changes nothing
    swapped = overfit_fit.component_roles(components.flip(1), 1 - selected, 1.0 - w2, gt, visibility)
    assert swapped == roles
    components[0, 1, 2, 4] = 17.0  # row 2's background component pulled to t = 0.7: held at row 1 only
    held_once = overfit_fit.component_roles(components, selected, w2, gt)["background side"]
    assert held_once == [50.0, 100.0, 50.0, 100.0, 50.0, 100.0, 100.0]
    with pytest.raises(ValueError, match="components"):
        overfit_fit.component_roles(components[:, :1], selected, w2, gt)


def test_overfit_fit_mixture_state_reads_inference_selection_and_the_finest_training_weights(monkeypatch):
    from hydra.utils import instantiate

    from mixdepth.config import compose_config

    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    overfit_fit = _script("overfit_fit")
    cfg = compose_config(
        "train", ["experiment=synthetic_repro", "model=mixture", "mode=S", "data.height=64", "data.width=64"]
    )
    batch = overfit_fit.fit_batch(cfg, 2, "self")
    torch.manual_seed(0)
    system = instantiate(cfg.system).train()
    components, selected, w2 = overfit_fit.mixture_state(system, batch)
    assert system.training  # its mode restored
    with torch.no_grad():
        params = system.eval().method.decode(system.depth_net(batch["inputs"]["0"])[0])
    torch.testing.assert_close(components, 1.0 / params.mu)
    assert torch.equal(selected, (params.alpha[:, 0] >= system.method.alpha_threshold).long())
    assert w2.shape == (2, 64, 64) and bool(((w2 >= 0) & (w2 <= 1)).all()) and 0.0 < float(w2.std())


def test_true_depth_weights_state_pairs_paste_only_at_the_background_side(monkeypatch):
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    true_depth_weights = _script("true_depth_weights")
    gt = torch.full((1, 1, 4, 8), 10.0)
    gt[..., 4:] = 20.0
    components = torch.stack([gt[:, 0] * 1.1, gt[:, 0] * 0.9], dim=1)  # component 2 is the nearer everywhere
    components[0, 0, :, 6] = 5.0  # ... except in column 6
    background = torch.zeros(1, 4, 8, dtype=torch.bool)
    background[0, :, 4] = True
    pairs = true_depth_weights.state_pairs(gt, components, background)
    assert tuple(pairs) == true_depth_weights.STATE_PAIRS
    nearer, farther = components.min(1, keepdim=True).values, components.max(1, keepdim=True).values
    assert float(nearer[0, 0, 0, 6]) == 5.0 and float(farther[0, 0, 0, 6]) == 18.0
    carried = gt.clone()
    carried[..., 4] = 10.0  # the 3x3 minimum carries the foreground one column over the step
    torch.testing.assert_close(pairs["carried foreground / truth"][0], carried)
    torch.testing.assert_close(pairs["fitted nearer / fitted farther"][0], nearer)
    torch.testing.assert_close(pairs["fitted nearer / fitted farther"][1], farther)
    pasted = pairs["carried foreground / truth, fitted farther at the background side"][1]
    assert torch.equal(pasted[..., 4], farther[..., 4]) and torch.equal(pasted[..., :4], gt[..., :4])
    context = pairs["carried foreground / fitted farther, truth at the background side"][1]
    assert torch.equal(context[..., 4], gt[..., 4]) and torch.equal(context[..., 5:], farther[..., 5:])


def test_true_depth_weights_pair_weights_are_even_for_equal_hypotheses_and_favour_the_truth(monkeypatch):
    from hydra.utils import instantiate

    from mixdepth.config import compose_config

    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    true_depth_weights = _script("true_depth_weights")
    overfit_fit = _script("overfit_fit")
    cfg = compose_config("train", ["experiment=synthetic_repro", "model=mixture", "mode=S"])
    batch = overfit_fit.fit_batch(cfg, 1, "self")
    method = instantiate(cfg.system).method
    gt = batch["depth_gt"]
    torch.testing.assert_close(true_depth_weights.pair_weights(method, batch, gt, gt), torch.full_like(gt[:, 0], 0.5))
    w2 = true_depth_weights.pair_weights(method, batch, 1.5 * gt, gt)  # a wrong depth against the truth
    assert float((w2 > 0.5).double().mean()) > 0.7
    carried = true_depth_weights.carried_foreground(gt)
    expected = true_depth_weights.pair_weights(method, batch, carried, gt)
    torch.testing.assert_close(true_depth_weights.truth_weights(method, batch), expected)


def _finished_run(root: Path, curve: list[float]) -> Path:
    """A research run directory as research_runs.sh leaves it, with a hand-written validation curve."""
    from torch.utils.tensorboard import SummaryWriter

    run = root / "sec_test_mixture_S"
    (run / "tensorboard").mkdir(parents=True)
    (run / "metrics.json").write_text('{"AbsRel": 12.5, "FlyingPoints": 40.25, "num_images": 64}')
    (run / "overrides.txt").write_text("experiment=synthetic_repro model=mixture mode=S\n")
    (run / "wall_seconds.txt").write_text("1234\n")
    (run / "provenance.json").write_text('[{"code": {"commit": "abc", "dirty": false}}]')
    writer = SummaryWriter(str(run / "tensorboard"))
    for step, value in enumerate(curve):
        writer.add_scalar("val/AbsRel", value, step)
        writer.add_scalar("train/loss", 1.0, step)
        writer.add_scalar("train/stats/alpha", 0.5, step)  # neither a validation nor a loss curve: not archived
    writer.close()
    return run


def test_research_archive_keeps_what_the_table_reads(tmp_path):
    table, archive = _script("research_table"), _script("research_archive")
    run = _finished_run(tmp_path, [30.0, 20.0, 25.0, 22.0])
    record_path = archive.archive(run, tmp_path / "runs")
    record = table.load_run(record_path)
    assert record["validation"] == {"val/AbsRel": [30.0, 20.0, 25.0, 22.0]}
    assert record["training"] == {"train/loss": [1.0, 1.0, 1.0, 1.0]}
    assert record["wall_seconds"] == 1234 and record["provenance"][0]["code"]["commit"] == "abc"
    assert record["metrics"]["FlyingPoints"] == 40.25
    # the row from the record is the row from the directory; worst after the best (25) over the best (20): 1.25
    assert table.row(record) == table.row(table.load_run(run))
    assert "| 1.25 | 1234 |" in table.row(record) and "40.250" in table.row(record)


def test_research_archive_never_replaces_a_record_silently(tmp_path):
    archive = _script("research_archive")
    run = _finished_run(tmp_path, [10.0])
    path = archive.archive(run, tmp_path / "runs")
    path.write_text('{"edited": true}')
    with pytest.raises(FileExistsError, match="replace"):
        archive.archive(run, tmp_path / "runs")
    assert path.read_text() == '{"edited": true}'
    archive.archive(run, tmp_path / "runs", replace=True)
    assert "edited" not in path.read_text()
    with pytest.raises(FileNotFoundError, match="metrics.json"):
        archive.archive(tmp_path / "unfinished", tmp_path / "runs")


def test_first_and_last_fifth_of_a_curve():
    fifths = _script("research_table").first_and_last_fifth
    assert fifths([float(v) for v in range(1, 11)]) == (1.5, 9.5)  # fifths of ten values: (1, 2) and (9, 10)
    assert fifths([3.0, 4.0]) == (3.0, 4.0)  # fewer than five values: one value each
    with pytest.raises(ValueError, match="empty"):
        fifths([])


def test_loss_ab_patches_name_the_bad_part_and_restore_the_attribute():
    # experiments/loss_ab.py toggles a lever by patching a module attribute; a typo must fail before minutes of
    # timing, naming the patch, and every patch must be undone after its call.
    loss_ab = _script("loss_ab")
    from mixdepth.core import propagation

    with pytest.raises(SystemExit, match="module:attribute=value"):
        loss_ab.parse_patch("mixdepth.core.propagation._fused_warp_takes")
    with pytest.raises(SystemExit, match="no attribute 'no_such_lever'"):
        loss_ab.parse_patch("mixdepth.core.propagation:no_such_lever=False")
    with pytest.raises(SystemExit, match="does not evaluate"):
        loss_ab.parse_patch("mixdepth.core.propagation:_fused_warp_takes=lambda *a:")
    original = propagation._fused_warp_takes
    patch = loss_ab.parse_patch("mixdepth.core.propagation:_fused_warp_takes=lambda *args: False")
    with loss_ab.patched([patch]):
        assert propagation._fused_warp_takes(None) is False
    assert propagation._fused_warp_takes is original


def test_run_spec_reads_inference_options_after_the_run():
    run_spec = _script("boundary_breakdown").run_spec
    assert run_spec("logs/research/a") == (Path("logs/research/a"), {})
    path, options = run_spec("logs/research/a@alpha_guide_radius=8,alpha_guide_eps=1e-4")
    assert path == Path("logs/research/a") and options == {"alpha_guide_radius": 8, "alpha_guide_eps": 1e-4}
    assert isinstance(options["alpha_guide_radius"], int)
    with pytest.raises(SystemExit, match="key=number"):
        run_spec("a@alpha_guide_radius")
    with pytest.raises(SystemExit, match="key=number"):
        run_spec("a@alpha_guide_radius=wide")


def test_guided_selection_reads_back_the_labels_it_writes(monkeypatch):
    monkeypatch.syspath_prepend(str(EXPERIMENTS))  # guided_selection imports its sibling selection_threshold
    script = _script("guided_selection")
    for setting in [(8, 1e-3), (8, 1e-4), (1, 1e-2), script.OFF]:
        assert script.parse_label(script.label(setting)) == setting
    # The knob's grid runs from the filter everywhere (None) towards eq. 14, each point a valid option value.
    assert script.KNOWN[0] is None and all(0 < k <= 1 for k in script.KNOWN[1:])


def test_pose_axis_errors_by_hand(monkeypatch):
    """A true pose turned by 0.2 deg of pitch and 0.1 deg of roll, its translation 10 % longer: the errors name each
    part; a translation turned sideways by 0.01 rad changes the direction's x component by about 0.01."""
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    accuracy = _script("pose_accuracy")
    from mixdepth.core.geometry import pose_vec_to_matrix

    truth = pose_vec_to_matrix(torch.tensor([[0.001, 0.02, -0.002]]), torch.tensor([[0.0, 0.0, -0.8]]))[0].double()
    turn = pose_vec_to_matrix(torch.deg2rad(torch.tensor([[0.2, 0.0, 0.1]])).double(), torch.zeros(1, 3).double())[0]
    predicted = turn @ truth
    predicted[:3, 3] = 1.1 * truth[:3, 3]
    errors = accuracy.pose_axis_errors(predicted, truth)
    assert errors["pitch"] == pytest.approx(0.2, abs=1e-6) and errors["roll"] == pytest.approx(0.1, abs=1e-6)
    assert errors["yaw"] == pytest.approx(0.0, abs=1e-6) and errors["length"] == pytest.approx(1.1)
    assert max(errors[f"dir_{axis}"] for axis in "xyz") == pytest.approx(0.0, abs=1e-9)
    sideways = truth.clone()
    sideways[:3, 3] = torch.tensor([0.8 * 0.01, 0.0, -0.8 * (1 - 0.01**2) ** 0.5]).double()
    errors = accuracy.pose_axis_errors(sideways, truth)
    assert errors["dir_x"] == pytest.approx(0.01, rel=1e-6) and errors["pitch"] == pytest.approx(0.0, abs=1e-9)


def test_target_consistency_counts_by_hand(monkeypatch):
    """Three epochs, four pixels: one keeps its target (alpha agrees, the truth too), one flips twice (alpha agrees
    at the last epoch), one flips once (alpha does not agree), one is not usable at the last epoch (left out)."""
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    consistency = _script("target_consistency")
    usable = [torch.tensor([True, True, True, True]), torch.tensor([True, True, True, True]),
              torch.tensor([True, True, True, False])]  # fmt: skip
    targets = [torch.tensor([True, False, False, True]), torch.tensor([True, True, False, False]),
               torch.tensor([True, False, True, True])]  # fmt: skip
    alpha_last = torch.tensor([True, False, False, True])
    truth = torch.tensor([True, True, True, True])
    counts = consistency.consistency_counts(usable, targets, alpha_last, truth)
    assert counts == {"pixels": 3, "pairs": 6, "flips": 3, "stable": 1, "stable_learnt": 1, "unstable_learnt": 1,
                      "stable_right": 1, "flips 1": 1, "flips 2": 2}  # fmt: skip
    assert consistency.shares(counts)["target flips per epoch"] == pytest.approx(50.0)
    assert consistency.shares(counts)["target flips into epoch 2"] == pytest.approx(200 / 3)


def test_target_consistency_reads_the_epoch_checkpoints_in_epoch_order(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    consistency = _script("target_consistency")
    (tmp_path / "checkpoints").mkdir()
    with pytest.raises(ValueError, match="holds 0 per-epoch checkpoint"):
        consistency.epoch_checkpoints(tmp_path)
    for name in ("epoch10", "epoch2", "best", "last", "epoch0"):
        (tmp_path / "checkpoints" / f"{name}.ckpt").touch()
    assert consistency.epoch_checkpoints(tmp_path) == ["epoch0", "epoch2", "epoch10"]


def test_target_consistency_features_by_hand(monkeypatch):
    """The misfit features on hand-worked maps: a single bright pixel's texture, a lone target among its opposites,
    and terciles with a NaN left out."""
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    consistency = _script("target_consistency")
    image = torch.zeros(3, 3, 3)
    image[:, 1, 1] = 0.8
    grain = consistency.texture(image)
    assert grain[1, 1] == pytest.approx(0.8) and grain[0, 1] == pytest.approx(0.2) and grain[0, 0] == 0
    target = torch.zeros(3, 3, dtype=torch.bool)
    target[1, 1] = True
    matched = torch.ones(3, 3, dtype=torch.bool)
    matched[2, 2] = False
    agreement = consistency.target_agreement(target, matched, radius=1)
    assert agreement[1, 1] == 0  # its seven matched neighbours all name the other component
    assert agreement[0, 0] == pytest.approx(2 / 3)  # (0, 1) and (1, 0) agree, (1, 1) does not
    assert agreement[2, 1] == pytest.approx(3 / 4)  # (1, 0), (1, 2), (2, 0) agree; (1, 1) not; (2, 2) unmatched
    lone = consistency.target_agreement(target, target, radius=1)
    assert lone[1, 1].isnan()
    values = torch.tensor([5.0, 1.0, 2.0, float("nan"), 3.0, 4.0, 6.0])
    learnt = torch.tensor([True, False, False, True, True, True, True])
    rows = consistency.tercile_shares(values, learnt)
    assert [count for _, count, _ in rows] == [2, 2, 2]
    assert [share for _, _, share in rows] == [0.0, 100.0, 100.0]
    assert rows[-1][0] == 6.0


def _two_planes(monkeypatch, left_m: float, right_m: float):
    """boundary_steps with no object in the scene, and a 12x12 GT of two planes (columns 0-5 at ``left_m``, 6-11 at
    ``right_m``) seen with a 100 px focal length."""
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    steps = _script("boundary_steps")
    monkeypatch.setattr(sys.modules["boundary_sides"], "object_mask", lambda dataset, index: torch.zeros(12, 12) > 0)
    gt = torch.full((1, 12, 12), left_m)
    gt[..., 6:] = right_m
    K = torch.tensor([[100.0, 0.0, 6.0], [0.0, 100.0, 6.0], [0.0, 0.0, 1.0]])
    return steps, gt, K


def test_boundary_steps_give_the_disparity_step_and_the_flying_margin_in_pixels(monkeypatch):
    """A 12x12 structure step, 25 m (columns 0-5) -> 50 m, seen by a stereo pair 0.5 m apart with a 100 px focal
    length: the step is 100 * 0.5 * (1/25 - 1/50) = 1 px on both sides, and the flying margin at the background's
    end, 10 % of the 25 m gap, is 100 * 0.5 * (1/47.5 - 1/50) = 0.0526 px."""
    steps, gt, K = _two_planes(monkeypatch, 25.0, 50.0)
    rows = steps.side_steps([{"depth_gt": gt, "K": K}], (1e-3, 80.0), 0.5)
    for side in ("structure near", "structure far"):
        assert rows[side]["pixels"] == [10.0]  # one column of rows 1-10: the metric drops the image border
        assert rows[side]["disparity step px"] == pytest.approx([1.0] * 3)
        assert rows[side]["flying margin px"] == pytest.approx([50 * (1 / 47.5 - 1 / 50)] * 3, abs=1e-3)
        assert rows[side]["fg m"] == [25.0] * 3 and rows[side]["bg m"] == [50.0] * 3
        assert rows[side]["occluded in right %"] == 0.0  # the nearer plane is on the left: it hides nothing
    assert rows["object near"]["pixels"] == [0.0] and "fg m" not in rows["object near"]
    with pytest.raises(ValueError, match="fg <= bg"):
        steps.disparity_step_px(torch.tensor([2.0]), torch.tensor([1.0]), 100.0, 0.5)


def test_occluded_in_right_hides_the_background_a_nearer_block_covers_and_no_more():
    """A row at 2 px of disparity with a block at 6 px over columns 10-19: the right view sees the block at
    columns 4-13, which covers the background columns 6-9 (they land at 4-7); the rest is visible. A block two
    pixels wide (columns 10-11, landing at 4-5) covers only columns 6 and 7, where a running minimum of
    ``x - d(x)`` would also hide 8 and 9. A step under ``step`` (0.4 px) hides nothing."""
    steps = _script("boundary_steps")
    block = torch.full((2, 30), 2.0)
    block[:, 10:20] = 6.0
    expected = torch.zeros(2, 30, dtype=torch.bool)
    expected[:, 6:10] = True
    assert torch.equal(steps.occluded_in_right(block), expected)
    thin = torch.full((1, 30), 2.0)
    thin[:, 10:12] = 6.0
    expected = torch.zeros(1, 30, dtype=torch.bool)
    expected[:, 6:8] = True
    assert torch.equal(steps.occluded_in_right(thin), expected)
    shallow = torch.full((1, 30), 2.0)
    shallow[:, 10:20] = 2.4
    assert not steps.occluded_in_right(shallow).any()
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        steps.occluded_in_right(block[None])


def test_boundary_steps_count_the_far_side_a_nearer_plane_on_its_right_hides(monkeypatch):
    """Columns 0-5 at 50 m (1 px of disparity for a 100 px focal length and a 0.5 m baseline), 6-11 at 12.5 m
    (4 px): the right view sees column 5 at 4 and the near plane's column 8 there, so the far side (column 5) is
    hidden and the near side (column 6) is not. The images show the far plane everywhere at 1 px, so at the hidden
    far side the truth still wins here, and the visible-only share has no far-side pixel to count."""
    steps, gt, K = _two_planes(monkeypatch, 50.0, 12.5)
    rows = steps.side_steps([{"depth_gt": gt, "K": K}], (1e-3, 80.0), 0.5)
    assert rows["structure far"]["occluded in right %"] == 100.0
    assert rows["structure near"]["occluded in right %"] == 0.0
    texture = torch.rand(3, 12, 13, generator=torch.Generator().manual_seed(0))
    left, right = texture[..., :12], texture[..., 1:]  # right(x - 1) = left(x): the far plane everywhere
    costs = steps.side_costs([{"depth_gt": gt, "K": K, "frames": {"0": left, "s": right}}], 0.5)
    assert costs["structure far"]["occluded in right %"] == 100.0
    assert costs["structure far"]["truth below other side"] == 100.0
    assert costs["structure far"]["truth below other side, visible"] == 0.0  # none visible: nothing counted
    assert costs["structure near"]["occluded in right %"] == 0.0
    assert (
        costs["structure near"]["truth below other side, visible"] == costs["structure near"]["truth below other side"]
    )


def test_hidden_flying_counts_the_flying_pixels_that_the_right_view_cannot_see(monkeypatch):
    """The two planes of the test above (the far side, column 5, hidden; the near side, column 6, not): a
    prediction flying at both sides (the midway depth on columns 5 and 6, rows 1-5 only) has half of each side's
    pixels flying, all of the far side's flying pixels hidden and none of the near side's."""
    steps, gt, K = _two_planes(monkeypatch, 50.0, 12.5)
    pred = gt[0].clone()
    pred[1:6, 5:7] = (50.0 + 12.5) / 2

    class Scored:
        dataset = [{"depth_gt": gt, "K": K}]

        @staticmethod
        def scored_components(index):
            return {"gt": gt[0], "pred": pred, "valid": gt[0] > 0}

    rows = steps.hidden_flying(Scored(), 0.5)
    assert rows["structure far"] == {
        "pixels": 10,
        "hidden %": 100.0,
        "flying %": 50.0,
        "of the flying, hidden %": 100.0,
    }
    assert rows["structure near"] == {"pixels": 10, "hidden %": 0.0, "flying %": 50.0, "of the flying, hidden %": 0.0}


def test_side_costs_find_the_photometric_error_preferring_the_side_the_images_show(monkeypatch):
    """A 12x12 pair that shows one plane at 2 px of disparity (25 m for a 100 px focal length and a 0.5 m baseline)
    while the GT puts columns 6-11 at 50 m (1 px): at the near side (column 5) the truth is what the images show and
    beats the other side's disparity; at the far side (column 6) the other side's disparity is what they show."""
    steps, gt, K = _two_planes(monkeypatch, 25.0, 50.0)
    texture = torch.rand(3, 12, 14, generator=torch.Generator().manual_seed(0))
    left, right = texture[..., :12], texture[..., 2:]  # right(x - 2) = left(x) everywhere
    shifted = steps.shift_right_image(right[None], torch.full((12, 12), 2.0))
    torch.testing.assert_close(shifted[0, :, :, 2:], left[:, :, 2:])
    rows = steps.side_costs([{"depth_gt": gt, "K": K, "frames": {"0": left, "s": right}}], 0.5)
    assert rows["structure near"]["pixels"] == rows["structure far"]["pixels"] == 10
    assert rows["structure near"]["truth below other side"] == 100.0
    assert rows["structure near"]["truth below midway"] == 100.0
    assert rows["structure far"]["truth below other side"] == 0.0
    assert rows["structure far"]["truth below midway"] == 0.0
    # The shiftable window: each pixel's error is the lowest centred error of the 3x3 pixels around it (a loop here).
    disparity = torch.rand(12, 12, generator=torch.Generator().manual_seed(1)) * 3
    centred = steps._error_at(left[None], right[None], disparity, "centred")
    shiftable = steps._error_at(left[None], right[None], disparity, "shiftable")
    for y in range(12):
        for x in range(12):
            around = centred[max(y - 1, 0) : y + 2, max(x - 1, 0) : x + 2]
            assert shiftable[y, x] == pytest.approx(float(around.min()))
    assert (shiftable < centred).any()
    with pytest.raises(ValueError, match="window must be"):
        steps.side_costs([], 0.5, window="best")
