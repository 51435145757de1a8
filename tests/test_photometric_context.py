"""The component error in the selected image's context, against a brute-force per-pixel substitution."""

import pytest
import torch

from mixdepth.core.photometric import photometric_error
from mixdepth.core.photometric_context import error_moments_in_context, selected_image

pytestmark = pytest.mark.usefixtures("single_thread")


def random_problem(seed: int = 0, height: int = 4, width: int = 5):
    generator = torch.Generator().manual_seed(seed)

    def rand(*shape):
        return torch.rand(*shape, generator=generator, dtype=torch.float64)

    color = rand(1, 3, height, width)
    context = rand(1, 3, height, width)
    target = rand(1, 3, height, width)
    sensitivity = rand(1, 3, height, width) - 0.5
    disp_var = 0.01 * rand(1, 1, height, width)
    return color, sensitivity, disp_var, context, target


def brute_force(color, sensitivity, disp_var, context, target):
    """For every pixel: the context image with only that pixel replaced by the component's colour, scored with the
    ordinary photometric error; the variance from autograd through that image."""
    _, _, height, width = color.shape
    mean = torch.zeros(1, 1, height, width, dtype=color.dtype)
    var = torch.zeros_like(mean)
    for v in range(height):
        for u in range(width):
            centre = color[0, :, v, u].clone().requires_grad_()
            image = context.clone()
            image[0, :, v, u] = centre
            error = photometric_error(image, target)[0, 0, v, u]
            (gradient,) = torch.autograd.grad(error, centre)
            mean[0, 0, v, u] = error.detach()
            var[0, 0, v, u] = (gradient * sensitivity[0, :, v, u]).sum().square() * disp_var[0, 0, v, u]
    return mean, var


@pytest.mark.parametrize("seed", [0, 1])
def test_matches_substituting_one_pixel_into_the_context(seed):
    problem = random_problem(seed)
    mean, var = error_moments_in_context(*problem)
    expected_mean, expected_var = brute_force(*problem)
    torch.testing.assert_close(mean, expected_mean, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(var, expected_var, rtol=1e-8, atol=1e-14)


def test_in_its_own_context_it_is_the_ordinary_error():
    color, sensitivity, disp_var, _, target = random_problem(2)
    mean, _ = error_moments_in_context(color, sensitivity, disp_var, color, target)
    torch.testing.assert_close(mean, photometric_error(color, target), rtol=1e-12, atol=1e-12)


def test_gradients_match_finite_differences():
    color, sensitivity, disp_var, context, target = (t.requires_grad_() for t in random_problem(3, 3, 4))

    def outputs(color, sensitivity, disp_var, context):
        mean, var = error_moments_in_context(color, sensitivity, disp_var, context, target)
        return mean, var

    assert torch.autograd.gradcheck(outputs, (color, sensitivity, disp_var, context), eps=1e-6, atol=1e-6)


def test_selected_image_follows_alpha():
    first, second = torch.zeros(1, 3, 2, 2), torch.ones(1, 3, 2, 2)
    alpha = torch.tensor([[[[0.2, 0.5], [0.7, 0.49]]]])
    picked = selected_image(first, second, alpha)
    assert picked[0, 0].tolist() == [[0.0, 1.0], [1.0, 0.0]]
    with pytest.raises(ValueError, match="alpha must be"):
        selected_image(first, second, alpha[:, :, :1])


def test_bad_shapes_raise():
    color, sensitivity, disp_var, context, target = random_problem()
    with pytest.raises(ValueError, match="context"):
        error_moments_in_context(color, sensitivity, disp_var, context[..., :4], target)
    with pytest.raises(ValueError, match="sensitivity"):
        error_moments_in_context(color, sensitivity[:, :1], disp_var, context, target)
    with pytest.raises(ValueError, match="disp_var"):
        error_moments_in_context(color, sensitivity, disp_var[..., :4], context, target)
