"""The correlation pose encoder: the cost volume and its soft-argmax against hand-made shifts, and its gradients."""

from __future__ import annotations

import pytest
import torch

from mixdepth.networks import PoseNet
from mixdepth.networks.correlation import expected_displacement, local_correlation


def test_correlation_peaks_at_the_shift_between_the_maps():
    """features_b is features_a moved by (dy, dx) = (1, -2): every interior position peaks at that displacement.

    Unit-length feature vectors (as the encoder uses): a vector's product with itself beats that with any other.
    """
    torch.manual_seed(0)
    a = torch.nn.functional.normalize(torch.randn(2, 8, 12, 16), dim=1)
    b = torch.zeros_like(a)
    # b(p + d) = a(p) with d = (1, -2): b[y + 1, x - 2] = a[y, x].
    b[:, :, 1:, :-2] = a[:, :, :-1, 2:]
    cost = local_correlation(a, b, max_dy=2, max_dx=3)
    assert cost.shape == (2, 5 * 7, 12, 16)
    best = cost.argmax(dim=1)[:, 2:-2, 3:-3]
    assert (best == (1 + 2) * 7 + (-2 + 3)).all()
    # The value at the true displacement is the channel mean of a^2, computed by hand.
    torch.testing.assert_close(cost[:, 3 * 7 + 1, 4, 5], (a[:, :, 4, 5] ** 2).mean(dim=1))


def test_correlation_compares_outside_positions_with_zeros():
    a, b = torch.ones(1, 2, 3, 3), torch.ones(1, 2, 3, 3)
    cost = local_correlation(a, b, max_dy=0, max_dx=1)
    # Displacement dx = +1 leaves the right column without a partner, dx = -1 the left one.
    assert cost[0, 2, :, -1].abs().max() == 0 and cost[0, 2, :, :-1].min() == 1
    assert cost[0, 0, :, 0].abs().max() == 0 and cost[0, 1].min() == 1


def test_expected_displacement_reads_a_peaked_cost_exactly_and_mixes_two_linearly():
    cost = torch.full((1, 3 * 5, 2, 2), -1e4)
    cost[0, 2 * 5 + 4, 0, 0] = 0.0  # (dy, dx) = (1, 2)
    cost[0, 0, 1, 1] = 0.0  # (-1, -2)
    cost[0, 1 * 5 + 0, 0, 1] = cost[0, 1 * 5 + 4, 0, 1] = 0.0  # (0, -2) and (0, 2): mean (0, 0)
    cost[0, 1 * 5 + 1, 1, 0] = 0.0  # (0, -1)
    flow = expected_displacement(cost, max_dy=1, max_dx=2, sharpness=1.0)
    expected = torch.tensor([[[2.0, 0.0], [-1.0, -2.0]], [[1.0, 0.0], [0.0, -1.0]]])
    torch.testing.assert_close(flow[0], expected)


def test_correlation_and_soft_argmax_gradients_match_finite_differences():
    generator = torch.Generator().manual_seed(1)
    a = torch.randn(1, 3, 5, 6, dtype=torch.float64, generator=generator, requires_grad=True)
    b = torch.randn(1, 3, 5, 6, dtype=torch.float64, generator=generator, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x, y: local_correlation(x, y, 1, 2), (a, b))
    sharpness = torch.tensor(3.0, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(
        lambda x, y, s: expected_displacement(local_correlation(x, y, 1, 2), 1, 2, s), (a, b, sharpness)
    )


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: local_correlation(torch.zeros(1, 2, 4, 4), torch.zeros(1, 2, 4, 5), 1, 1), "one shape"),
        (lambda: local_correlation(torch.zeros(1, 2, 4, 4), torch.zeros(1, 2, 4, 4), -1, 1), "max_dy"),
        (lambda: expected_displacement(torch.zeros(1, 8, 4, 4), 1, 1, 1.0), r"\(B, 9, H, W\)"),
        (lambda: PoseNet(architecture="flow"), "architecture must be one of"),
        (lambda: PoseNet(architecture="correlation", pretrained=True), "pretrained=true needs"),
    ],
)
def test_bad_arguments_are_named(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_correlation_pose_net_starts_near_identity_sees_the_order_and_trains():
    torch.manual_seed(0)
    net = PoseNet(architecture="correlation", rotation_scale=0.05, translation_scale=0.75)
    a, b = torch.rand(2, 3, 64, 96), torch.rand(2, 3, 64, 96)
    axisangle, translation = net(a, b)
    assert axisangle.shape == (2, 3) and translation.shape == (2, 3)
    assert axisangle.abs().max() < 0.05 * 0.1 and translation.abs().max() < 0.75 * 0.1
    with torch.no_grad():
        swapped = torch.cat(net(b, a), dim=1)
    assert (torch.cat([axisangle, translation], dim=1) - swapped).abs().max() > 0
    (axisangle.sum() + translation.sum()).backward()
    first = net.encoder.features[0][0].weight
    assert first.grad is not None and first.grad.abs().sum() > 0
    assert net.encoder.sharpness.grad is not None and net.encoder.sharpness.grad != 0


def test_vehicle_motion_matches_the_synthetic_cars_arc_and_ties_the_lateral_motion_to_the_yaw():
    from mixdepth.data.synthetic import SyntheticDataset
    from mixdepth.networks.pose import vehicle_translation

    dataset = SyntheticDataset("val", 4, 64, 96, frame_ids=["-1", "1"], seed=3)
    for index in range(4):
        T = dataset[index]["poses_gt"]["1"]  # T_1_from_0: the motion the pose network predicts for (0, 1)
        yaw = torch.atan2(T[0, 2], T[2, 2])
        # The generator's pitch and roll (+-0.3 deg) and vertical jitter make it inexact by a few millimetres.
        expected = vehicle_translation(torch.stack([torch.zeros(()), yaw, torch.zeros(())])[None], T[None, :3, 3])
        assert abs(float(expected[0, 0] - T[0, 3])) < 3e-3 < abs(float(T[0, 3]))
    torch.manual_seed(0)
    net = PoseNet(motion_model="vehicle", rotation_scale=0.05, translation_scale=0.75)
    net.head[-1].bias.data = torch.tensor([0.0, 0.4, 0.0, 0.3, 0.0, -1.0])  # a turning, forward-moving start
    axisangle, translation = net(torch.rand(2, 3, 64, 96), torch.rand(2, 3, 64, 96))
    torch.testing.assert_close(translation[:, 0], translation[:, 2] * torch.tan(axisangle[:, 1] / 2))
    translation[:, 0].sum().backward()
    assert net.head[-1].bias.grad[1] != 0 and net.head[-1].bias.grad[3] == 0  # the yaw, not the raw t_x, moves it
    with pytest.raises(ValueError, match="motion_model must be one of"):
        PoseNet(motion_model="ackermann")
