"""Autograd function for the 3x3-window variance sum of :func:`mixdepth.core.photometric.error_moments`.

The variance of the error at pixel ``i`` is a sum over the nine window offsets ``o`` (``j = i + o``, reflect-padded):

    var(i) = sum_o g_o(i)^2 V(j),      g_o(i) = m_o(i) sum_k c_k(i) F_k(j) + [o = 0] L(i),

with per-pixel coefficients ``c`` (``(B, K, H, W)``), fields ``F`` (``(B, K, H, W)``), the disparity variance ``V``
(``(B, 1, H, W)``), the L1 term ``L`` (``(B, 1, H, W)``) and the window multiplicities ``m_o`` (``(1, 1, H, W)``).
Written with plain tensor ops, autograd keeps every shifted slice and its backward allocates a zero-filled padded
tensor per slice; here the backward recomputes ``g_o`` and accumulates the gradients of the padded fields directly,
so memory stays at a few ``B x K x H x W`` buffers and the time roughly halves. Both passes run over blocks of
rows small enough to stay in cache, because each offset revisits the same maps (the loop is memory-bound).

On CPU a fused C++ kernel (``window_variance_cpu.cpp``) does the same arithmetic one image row at a time, with no
full-size intermediates. Torch builds it on first use (about 20 s, then cached under ``~/.cache/torch_extensions``
or ``$TORCH_EXTENSIONS_DIR``); with no C++ compiler the blocked eager form runs instead, with a warning, and
``MIXDEPTH_FUSED_KERNEL=0`` chooses the eager form outright.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path

import torch
import torch.nn.functional as F
from torch.autograd.function import once_differentiable

__all__ = ["window_variance", "fused_kernel_available", "fused_kernels_take", "FUSED_KERNEL_ENV"]

FUSED_KERNEL_ENV = "MIXDEPTH_FUSED_KERNEL"
# The fused CPU kernels: this module's window variance, the per-pixel SSIM moments of photometric.error_moments, the
# box mean of box_filter.py and the warp (colour and its disparity derivative) of propagation.warp_with_sensitivity.
_KERNEL_SOURCES = [
    Path(__file__).with_name(name)
    for name in ("window_variance_cpu.cpp", "ssim_moments_cpu.cpp", "box_filter_cpu.cpp", "warp_sensitivity_cpu.cpp")
]
# Headers the sources include. Torch's builder hashes only the sources, so their digest goes into the flags.
_KERNEL_HEADERS = [Path(__file__).with_name("window_variance_rows.h")]
_FUSED_DTYPES = (torch.float32, torch.float64)
_log = logging.getLogger(__name__)
_fused_ready = False  # set once the kernel is loaded and registered

_PAD = (1, 1, 1, 1)
OFFSETS = [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1)]


def _slice(padded: torch.Tensor, dy: int, dx: int, height: int, width: int) -> torch.Tensor:
    return padded[:, :, 1 + dy : 1 + dy + height, 1 + dx : 1 + dx + width]


def _offset_slope(
    coefs: torch.Tensor, padded_fields: torch.Tensor, weight: torch.Tensor, l1_term: torch.Tensor, dy: int, dx: int
) -> torch.Tensor:
    """``g_o`` for one offset: ``m_o sum_k c_k F_k(i + o)``, plus ``L`` at the centre offset; a fresh tensor."""
    height, width = coefs.shape[-2:]
    g = torch.linalg.vecdot(coefs, _slice(padded_fields, dy, dx, height, width), dim=1).unsqueeze(1).mul_(weight)
    if dy == 0 and dx == 0:
        g += l1_term
    return g


# Rows per block: the nine offsets revisit the same K-channel maps about 20 times per block, so a block is sized to
# stay in cache (about 2 MB of one K-channel map) instead of streaming whole maps from memory each time. Measured
# (K = 9, 192x640, forward + backward, 2 threads): batch 8, 0.52 s unblocked and 0.21 s in 5-row blocks; batch 16,
# 1.09 s unblocked and 0.52-0.59 s in 4-16-row blocks, 0.68 s in 2-row blocks (per-op overhead).
_BLOCK_BYTES = 2 << 20


def _block_rows(coefs: torch.Tensor) -> int:
    batch, channels, height, width = coefs.shape
    row_bytes = batch * channels * width * coefs.element_size()
    return max(1, min(height, _BLOCK_BYTES // row_bytes))


def _blocks(height: int, rows: int) -> Iterator[tuple[int, int]]:
    """``[start, stop)`` row ranges of ``rows`` rows covering ``0..height``; a block of rows ``[r0, r1)`` reads rows
    ``[r0, r1 + 2)`` of the padded maps (its one-row halo on each side)."""
    for start in range(0, height, rows):
        yield start, min(height, start + rows)


class _WindowVariance(torch.autograd.Function):
    @staticmethod
    def forward(ctx, coefs, fields, disp_var, l1_term, multiplicity):  # noqa: D102 - see module docstring
        height, width = coefs.shape[-2:]
        padded_fields = F.pad(fields, _PAD, mode="reflect")
        padded_var = F.pad(disp_var, _PAD, mode="reflect")
        var = torch.zeros_like(l1_term)
        for r0, r1 in _blocks(height, _block_rows(coefs)):
            rows = r1 - r0
            c, pf, pv = coefs[:, :, r0:r1], padded_fields[:, :, r0 : r1 + 2], padded_var[:, :, r0 : r1 + 2]
            l1, out, mult = l1_term[:, :, r0:r1], var[:, :, r0:r1], multiplicity[..., r0:r1, :]
            for index, (dy, dx) in enumerate(OFFSETS):
                g = _offset_slope(c, pf, mult[index], l1, dy, dx)
                out.addcmul_(g.square_(), _slice(pv, dy, dx, rows, width))
        ctx.save_for_backward(coefs, fields, disp_var, l1_term, multiplicity)
        return var

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_var):  # noqa: D102
        coefs, fields, disp_var, l1_term, multiplicity = ctx.saved_tensors
        height, width = coefs.shape[-2:]
        padded_fields = F.pad(fields, _PAD, mode="reflect")
        padded_var = F.pad(disp_var, _PAD, mode="reflect")
        grad_coefs = torch.zeros_like(coefs)
        grad_padded_fields = torch.zeros_like(padded_fields)
        grad_padded_var = torch.zeros_like(padded_var)
        grad_l1 = torch.empty_like(l1_term)
        twice_grad = 2 * grad_var
        for r0, r1 in _blocks(height, _block_rows(coefs)):
            rows = r1 - r0
            c, pf, pv = coefs[:, :, r0:r1], padded_fields[:, :, r0 : r1 + 2], padded_var[:, :, r0 : r1 + 2]
            l1, mult, g_var, g2 = (
                l1_term[:, :, r0:r1],
                multiplicity[..., r0:r1, :],
                grad_var[:, :, r0:r1],
                twice_grad[:, :, r0:r1],
            )
            g_c, g_pf, g_pv = (
                grad_coefs[:, :, r0:r1],
                grad_padded_fields[:, :, r0 : r1 + 2],
                grad_padded_var[:, :, r0 : r1 + 2],
            )
            for index, (dy, dx) in enumerate(OFFSETS):
                shifted = _slice(pf, dy, dx, rows, width)
                weight = mult[index]
                g = _offset_slope(c, pf, weight, l1, dy, dx)
                _slice(g_pv, dy, dx, rows, width).addcmul_(g_var, g.square())
                upstream = g.mul_(g2).mul_(_slice(pv, dy, dx, rows, width))  # d var / d g_o
                if dy == 0 and dx == 0:
                    grad_l1[:, :, r0:r1] = upstream
                scaled = upstream.mul_(weight)
                # In place, no temporaries: these two are the bulk of the work (K channels each).
                g_c.addcmul_(scaled, shifted)
                _slice(g_pf, dy, dx, rows, width).addcmul_(scaled, c)
        grad_fields = torch.ops.aten.reflection_pad2d_backward(grad_padded_fields, fields, list(_PAD))
        grad_disp_var = torch.ops.aten.reflection_pad2d_backward(grad_padded_var, disp_var, list(_PAD))
        return grad_coefs, grad_fields, grad_disp_var, grad_l1, None


def window_variance(
    coefs: torch.Tensor,
    fields: torch.Tensor,
    disp_var: torch.Tensor,
    l1_term: torch.Tensor,
    multiplicity: torch.Tensor,
) -> torch.Tensor:
    """``sum_o g_o(i)^2 V(i + o)`` over the reflect-padded 3x3 window (see the module docstring).

    Args:
        coefs: ``(B, K, H, W)`` coefficients at the centre pixel.
        fields: ``(B, K, H, W)`` fields at the neighbour.
        disp_var: ``(B, 1, H, W)`` disparity variance at the neighbour.
        l1_term: ``(B, 1, H, W)`` derivative of the L1 term (centre offset only).
        multiplicity: ``(9, 1, 1, H, W)`` window weight of each offset (row-major ``dy, dx`` in ``-1, 0, 1``),
            including the ``1/9`` box normalisation and reflect-padding multiplicities.

    Returns:
        ``(B, 1, H, W)``.
    """
    if coefs.shape != fields.shape or coefs.ndim != 4:
        raise ValueError(
            f"coefs and fields must be equal (B, K, H, W), got {tuple(coefs.shape)}, {tuple(fields.shape)}"
        )
    expected = (coefs.shape[0], 1, *coefs.shape[-2:])
    if tuple(disp_var.shape) != expected or tuple(l1_term.shape) != expected:
        raise ValueError(
            f"disp_var and l1_term must be {expected}, got {tuple(disp_var.shape)}, {tuple(l1_term.shape)}"
        )
    if tuple(multiplicity.shape) != (9, 1, 1, *coefs.shape[-2:]):
        raise ValueError(f"multiplicity must be (9, 1, 1, H, W), got {tuple(multiplicity.shape)}")
    inputs = (coefs, fields, disp_var, l1_term, multiplicity)
    if fused_kernels_take(*inputs):
        # Under torch.compile the graph keeps the op opaque and fuses the element-wise chain around it.
        return _fused_window_variance(*inputs)
    if torch.compiler.is_compiling():
        # Elsewhere under torch.compile the plain form is better: the compiler fuses the nine slices itself.
        return _window_variance_plain(*inputs)
    return _WindowVariance.apply(*inputs)


def fused_kernels_take(*tensors: torch.Tensor) -> bool:
    """Whether the fused CPU kernels can take these tensors: all on the CPU in one dtype, float32 or float64, and
    the kernels loaded. Under torch.compile only the flag is read (the compiled methods build the kernels before
    tracing), so the build never enters a traced graph."""
    dtype = tensors[0].dtype
    if dtype not in _FUSED_DTYPES or any(t.device.type != "cpu" or t.dtype != dtype for t in tensors):
        return False
    return _fused_ready if torch.compiler.is_compiling() else fused_kernel_available()


def _isa_flags() -> tuple[str, list[str]]:
    """The vector instructions to build for: AVX2 + FMA where this CPU has them (about twice as fast as the x86-64
    baseline, measured), else the compiler's default. The build is cached per name, so each gets its own."""
    try:
        cpu_flags = Path("/proc/cpuinfo").read_text().split()
    except OSError:
        return "", []
    if "avx2" in cpu_flags and "fma" in cpu_flags:
        return "_avx2", ["-mavx2", "-mfma"]
    return "", []


@functools.cache
def fused_kernel_available() -> bool:
    """Whether the fused CPU kernel is built and loaded (built here on the first call); False, with a warning, where
    it cannot be built, and False without trying when ``MIXDEPTH_FUSED_KERNEL=0``."""
    if os.environ.get(FUSED_KERNEL_ENV, "1") == "0":
        return False
    suffix, isa = _isa_flags()
    # The ninja that torch's builder calls may live only in this interpreter's environment, which need not be active.
    saved_path = os.environ.get("PATH", "")
    os.environ["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), saved_path])
    try:
        from torch.utils.cpp_extension import load

        _log.info("loading the fused CPU kernels (built on their first use on a machine: about 20 s)")
        load(
            name=f"mixdepth_window_variance{suffix}",
            sources=[str(path) for path in _KERNEL_SOURCES],
            extra_cflags=["-O3", "-fopenmp", *isa, f"-DMIXDEPTH_HEADERS_DIGEST={_headers_digest()}"],
            extra_ldflags=["-fopenmp"],
            is_python_module=False,
        )
    except Exception as error:  # any build failure means: run the eager form
        warnings.warn(
            f"the fused CPU kernels ({', '.join(path.name for path in _KERNEL_SOURCES)}) could not be built "
            f"({error}); using the eager forms, which are slower (set {FUSED_KERNEL_ENV}=0 to skip the attempt)",
            RuntimeWarning,
            stacklevel=2,
        )
        return False
    finally:
        os.environ["PATH"] = saved_path
    _register_fused_op()
    global _fused_ready
    _fused_ready = True
    return True


def _headers_digest() -> str:
    """A digest of the kernels' headers, so that changing one rebuilds the kernels (torch hashes the flags)."""
    digest = hashlib.sha256()
    for path in _KERNEL_HEADERS:
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _register_fused_op() -> None:
    """Shape rules and the derivative of the loaded ops, so that autograd and ``torch.compile`` (which keeps them
    opaque) can use them like built-in ones."""
    forward, backward = "mixdepth_kernels::window_variance_forward", "mixdepth_kernels::window_variance_backward"

    def forward_shape(coefs, fields, disp_var, l1_term, multiplicity):
        return disp_var.new_empty(disp_var.shape)

    def backward_shapes(grad_var, coefs, fields, disp_var, l1_term, multiplicity):
        return tuple(t.new_empty(t.shape) for t in (coefs, fields, disp_var, l1_term))

    def setup_context(ctx, inputs, output) -> None:
        ctx.save_for_backward(*inputs)

    def derivative(ctx, grad_var):
        grads = torch.ops.mixdepth_kernels.window_variance_backward(grad_var.contiguous(), *ctx.saved_tensors)
        return (*grads, None)

    torch.library.register_fake(forward)(forward_shape)
    torch.library.register_fake(backward)(backward_shapes)
    torch.library.register_autograd(forward, derivative, setup_context=setup_context)


def _fused_window_variance(coefs, fields, disp_var, l1_term, multiplicity) -> torch.Tensor:
    inputs = [t.contiguous() for t in (coefs, fields, disp_var, l1_term, multiplicity)]
    return torch.ops.mixdepth_kernels.window_variance_forward(*inputs)


def _window_variance_plain(coefs, fields, disp_var, l1_term, multiplicity) -> torch.Tensor:
    height, width = coefs.shape[-2:]
    padded_fields = F.pad(fields, _PAD, mode="reflect")
    padded_var = F.pad(disp_var, _PAD, mode="reflect")
    var = torch.zeros_like(l1_term)
    for index, (dy, dx) in enumerate(OFFSETS):
        g = _offset_slope(coefs, padded_fields, multiplicity[index], l1_term, dy, dx)
        var = var + g.square() * _slice(padded_var, dy, dx, height, width)
    return var
