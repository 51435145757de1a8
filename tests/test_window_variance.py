"""The blocked window-variance autograd function and the fused CPU kernel against a per-pixel loop and against
autograd of the plain form."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from mixdepth.core import window_variance as wv


def _inputs(batch=2, channels=3, height=7, width=5, seed=0):
    generator = torch.Generator().manual_seed(seed)

    def draw(*shape):
        return torch.randn(*shape, generator=generator, dtype=torch.float64)

    coefs, fields = draw(batch, channels, height, width), draw(batch, channels, height, width)
    disp_var = draw(batch, 1, height, width).abs()
    l1_term = draw(batch, 1, height, width)
    multiplicity = draw(9, 1, 1, height, width).abs()
    return coefs, fields, disp_var, l1_term, multiplicity


def _reflect(index: int, size: int) -> int:
    return -index if index < 0 else 2 * (size - 1) - index if index >= size else index


def _loop(coefs, fields, disp_var, l1_term, multiplicity) -> np.ndarray:
    """``sum_o g_o(i)^2 V(i + o)`` written out pixel by pixel with reflected neighbours."""
    c, f, v, l1, m = (t.numpy() for t in (coefs, fields, disp_var, l1_term, multiplicity))
    batch, _, height, width = c.shape
    out = np.zeros((batch, 1, height, width))
    for b in range(batch):
        for y in range(height):
            for x in range(width):
                for index, (dy, dx) in enumerate(wv.OFFSETS):
                    ny, nx = _reflect(y + dy, height), _reflect(x + dx, width)
                    g = m[index, 0, 0, y, x] * float(c[b, :, y, x] @ f[b, :, ny, nx])
                    if dy == 0 and dx == 0:
                        g += l1[b, 0, y, x]
                    out[b, 0, y, x] += g * g * v[b, 0, ny, nx]
    return out


def _assert_equals_the_loop_and_the_plain_gradients(function, inputs, seed: int) -> None:
    """``function``'s values against the per-pixel loop, its gradients against autograd of the plain form."""
    leaves = [t.clone().requires_grad_(i < 4) for i, t in enumerate(inputs)]
    result = function(*leaves)
    np.testing.assert_allclose(result.detach().numpy(), _loop(*inputs), rtol=1e-12, atol=1e-12)

    plain_leaves = [t.clone().requires_grad_(i < 4) for i, t in enumerate(inputs)]
    plain = wv._window_variance_plain(*plain_leaves)
    upstream = torch.randn(plain.shape, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    result.backward(upstream)
    plain.backward(upstream)
    for name, got, want in zip(("coefs", "fields", "disp_var", "l1_term"), leaves, plain_leaves, strict=False):
        torch.testing.assert_close(got.grad, want.grad, rtol=1e-12, atol=1e-12, msg=f"gradient of {name}")


@pytest.mark.parametrize("block_rows", [1, 2, 3, 7, 100])
def test_blocked_window_variance_equals_the_pixel_loop_and_the_plain_gradients(monkeypatch, block_rows):
    inputs = _inputs()
    batch, channels, _, width = inputs[0].shape
    # A block budget of exactly ``block_rows`` rows of one K-channel map (H = 7: blocks that do not divide it).
    monkeypatch.setattr(wv, "_BLOCK_BYTES", block_rows * batch * channels * width * 8)
    assert wv._block_rows(inputs[0]) == min(block_rows, 7)

    _assert_equals_the_loop_and_the_plain_gradients(wv._WindowVariance.apply, inputs, seed=1)


def test_window_variance_passes_gradcheck_in_several_blocks(monkeypatch):
    inputs = _inputs(batch=1, channels=2, height=5, width=4, seed=3)
    monkeypatch.setattr(wv, "_BLOCK_BYTES", 2 * 2 * 4 * 8)  # two rows per block: blocks of 2, 2, 1
    leaves = tuple(t.requires_grad_(i < 4) for i, t in enumerate(inputs))
    assert torch.autograd.gradcheck(wv._WindowVariance.apply, leaves)


def test_window_variance_names_the_input_of_the_wrong_shape():
    coefs, fields, disp_var, l1_term, multiplicity = _inputs()
    with pytest.raises(ValueError, match="coefs and fields"):
        wv.window_variance(coefs, fields[:, :2], disp_var, l1_term, multiplicity)
    with pytest.raises(ValueError, match="multiplicity"):
        wv.window_variance(coefs, fields, disp_var, l1_term, multiplicity[:8])


# The fused CPU kernel: built by torch's extension builder, which needs a C++ compiler. Where there is one (CI, every
# development machine of this project) the kernel must build; elsewhere the eager form runs and these tests skip.
needs_compiler = pytest.mark.skipif(
    shutil.which("c++") is None and shutil.which("g++") is None, reason="no C++ compiler to build the fused kernel"
)


@needs_compiler
@pytest.mark.parametrize(
    ("batch", "channels", "height", "width"),
    # Widths 2-6: borders only or a few interior columns; 17 and 37: one and two 16-column strips plus a tail. 2 x 70
    # rows: three of the backward's 64-row chunks, their shared rows inside an image and across two.
    [
        (2, 9, 7, 5),
        (1, 1, 2, 2),
        (1, 3, 2, 6),
        (3, 2, 5, 2),
        (1, 2, 3, 3),
        (1, 2, 4, 4),
        (1, 4, 9, 17),
        (1, 9, 4, 37),
        (2, 2, 70, 6),
        (33, 2, 4, 5),
    ],
)
def test_fused_kernel_equals_the_pixel_loop_and_the_plain_gradients(batch, channels, height, width):
    assert wv.fused_kernel_available(), "the fused kernel did not build although a compiler is present"
    inputs = _inputs(batch, channels, height, width, seed=height * width)
    _assert_equals_the_loop_and_the_plain_gradients(wv._fused_window_variance, inputs, seed=2)


@needs_compiler
def test_fused_kernel_passes_gradcheck_and_is_what_window_variance_runs_on_cpu(monkeypatch):
    leaves = [t.requires_grad_(i < 4) for i, t in enumerate(_inputs(batch=1, channels=2, height=4, width=3))]
    assert torch.autograd.gradcheck(wv._fused_window_variance, leaves)
    calls = []
    monkeypatch.setattr(wv, "_fused_window_variance", lambda *args: calls.append(args) or args[3])
    wv.window_variance(*leaves)
    assert len(calls) == 1
    wv.window_variance(*(t.float() for t in leaves))  # float32 too
    assert len(calls) == 2


@needs_compiler
def test_fused_kernel_gives_the_same_bits_on_any_number_of_threads():
    # Each thread owns whole output rows, so the partition must not change a single value; a race would.
    assert wv.fused_kernel_available()
    inputs = [t.float() for t in _inputs(batch=3, channels=9, height=40, width=33, seed=5)]
    upstream = torch.randn(3, 1, 40, 33, generator=torch.Generator().manual_seed(6))
    threads = torch.get_num_threads()
    results = []
    try:
        for count in (1, 2, 3):
            torch.set_num_threads(count)
            out = torch.ops.mixdepth_kernels.window_variance_forward(*inputs)
            results.append((out, *torch.ops.mixdepth_kernels.window_variance_backward(upstream, *inputs)))
    finally:
        torch.set_num_threads(threads)
    for other in results[1:]:
        for want, got in zip(results[0], other, strict=True):
            assert torch.equal(want, got)


def _product_inputs(batch, colours, height, width, seed, dtype=torch.float64):
    coefs, _, disp_var, l1_term, multiplicity = _inputs(batch, 3 * colours, height, width, seed)
    generator = torch.Generator().manual_seed(seed + 1)
    sens, x, y = (torch.randn(batch, colours, height, width, generator=generator, dtype=torch.float64) for _ in "sxy")
    multiplicity = multiplicity.reshape(9, 1, 1, height, width)
    return [t.to(dtype) for t in (coefs, sens, x, y, disp_var, l1_term, multiplicity)]


@needs_compiler
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize(
    ("batch", "colours", "height", "width"), [(2, 3, 7, 5), (1, 1, 2, 2), (1, 2, 3, 6), (1, 3, 3, 4), (1, 3, 5, 37)]
)
def test_products_kernel_equals_the_window_variance_of_the_stacked_fields_s_xs_ys(batch, colours, height, width, dtype):
    # window_variance_products_* form F = (s, x s, y s) row by row. Reference: the stacked op on fields stacked by
    # torch (itself checked against the per-pixel loop above), and its field gradient taken back to s and x by the
    # chain rule, d/ds = g_F0 + x g_F1 + y g_F2, d/dx = s g_F1.
    assert wv.fused_kernel_available()
    coefs, sens, x, y, disp_var, l1_term, multiplicity = _product_inputs(batch, colours, height, width, 3, dtype)
    upstream = torch.randn(disp_var.shape, generator=torch.Generator().manual_seed(4), dtype=torch.float64).to(dtype)
    fields = torch.cat([sens, x * sens, y * sens], dim=1)
    ops = torch.ops.mixdepth_kernels
    stacked = ops.window_variance_forward(coefs, fields, disp_var, l1_term, multiplicity)
    products = ops.window_variance_products_forward(coefs, sens, x, y, disp_var, l1_term, multiplicity)
    assert torch.equal(products, stacked)  # the same products in the same order
    g_coefs, g_fields, g_var, g_l1 = ops.window_variance_backward(
        upstream, coefs, fields, disp_var, l1_term, multiplicity
    )
    got = ops.window_variance_products_backward(upstream, coefs, sens, x, y, disp_var, l1_term, multiplicity)
    g0, g1, g2 = g_fields.chunk(3, dim=1)
    tolerance = {"rtol": 1e-5, "atol": 1e-5} if dtype == torch.float32 else {"rtol": 1e-12, "atol": 1e-12}
    for name, value, want in zip(
        ("coefs", "sensitivity", "x", "disp_var", "l1_term"),
        got,
        (g_coefs, g0 + x * g1 + y * g2, sens * g1, g_var, g_l1),
        strict=True,
    ):
        torch.testing.assert_close(value, want, **tolerance, msg=f"gradient of {name}")


@needs_compiler
def test_products_kernel_gives_the_same_bits_on_any_number_of_threads():
    assert wv.fused_kernel_available()
    inputs = _product_inputs(batch=3, colours=3, height=40, width=33, seed=7, dtype=torch.float32)
    upstream = torch.randn(3, 1, 40, 33, generator=torch.Generator().manual_seed(8))
    ops = torch.ops.mixdepth_kernels
    threads = torch.get_num_threads()
    results = []
    try:
        for count in (1, 2, 3):
            torch.set_num_threads(count)
            out = ops.window_variance_products_forward(*inputs)
            results.append((out, *ops.window_variance_products_backward(upstream, *inputs)))
    finally:
        torch.set_num_threads(threads)
    for other in results[1:]:
        for want, got in zip(results[0], other, strict=True):
            assert torch.equal(want, got)


def test_failed_kernel_build_warns_and_falls_back_to_the_eager_form(monkeypatch):
    import torch.utils.cpp_extension as cpp_extension

    def broken_build(**kwargs):
        raise RuntimeError("no compiler here")

    inputs = _inputs()
    want = wv._WindowVariance.apply(*inputs)
    monkeypatch.setattr(cpp_extension, "load", broken_build)
    wv.fused_kernel_available.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="window_variance_cpu.cpp.*could not be built.*no compiler here"):
            assert not wv.fused_kernel_available()
        torch.testing.assert_close(wv.window_variance(*inputs), want, rtol=0, atol=0)
        wv.fused_kernel_available.cache_clear()
        monkeypatch.setenv(wv.FUSED_KERNEL_ENV, "0")
        assert not wv.fused_kernel_available()  # switched off: no attempt, no warning
    finally:
        wv.fused_kernel_available.cache_clear()


def test_a_changed_kernel_header_changes_the_build_flags(monkeypatch, tmp_path):
    # Torch's builder hashes the sources and the flags, not the headers the sources include; a header edit must
    # still rebuild the kernels, so its digest rides in the flags.
    import torch.utils.cpp_extension as cpp_extension

    header = tmp_path / "rows.h"
    flags = []

    def record_build(**kwargs):
        flags.append(kwargs["extra_cflags"])
        raise RuntimeError("recorded")

    monkeypatch.setattr(cpp_extension, "load", record_build)
    monkeypatch.setattr(wv, "_KERNEL_HEADERS", [header])
    try:
        for text in ("int a;", "int b;"):
            header.write_text(text)
            wv.fused_kernel_available.cache_clear()
            with pytest.warns(RuntimeWarning, match="recorded"):
                wv.fused_kernel_available()
    finally:
        wv.fused_kernel_available.cache_clear()
    digests = [[flag for flag in f if flag.startswith("-DMIXDEPTH_HEADERS_DIGEST=")] for f in flags]
    assert all(len(d) == 1 for d in digests) and digests[0] != digests[1]
