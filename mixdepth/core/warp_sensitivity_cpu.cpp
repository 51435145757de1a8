// Fused CPU kernel of the warped colour's derivative with respect to the disparity (mixdepth/core/propagation.py,
// warp_with_sensitivity; paper eqs. 3-4): per target pixel, the bilinear derivative of the source image at the
// warped position, dotted with the position's derivative in the disparity,
//
//   s_c = (D_u + fy D_uv) ju + (D_v + fx D_uv) jv,   zero where the warp is invalid,
//
// with the cell's corner differences D_u = C01 - C00, D_v = C10 - C00, D_uv = C11 - C10 - C01 + C00, the position
// (u, v) clamped to the image, the cell (floor u, floor v) clamped to the last one, fx = u - floor u, fy = v - floor v,
// and (ju, jv) = d(u, v) / d disparity. The eager form builds the three difference maps of the whole image, stacks
// them, gathers them at the cells and combines them: about fifteen passes over (B, C, H, W) maps each way; here each
// pixel reads its four corners once. The backward gives the gradients of (u, v) (through fx and fy; the cell index
// has none, and the clamp passes it strictly inside [0, size - 1], as torch.clamp's backward does: measured, it gives
// zero at both bounds) and of (ju, jv); the image is a
// constant here (the Python side keeps the eager form where it needs a gradient).
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <cmath>
#include <tuple>

namespace {

// The cell and fractional position of one clamped coordinate; `pass` is clamp's derivative (1 on (0, size - 1)).
template <typename T>
struct Axis {
  int64_t cell;
  T fraction, pass;

  Axis(T raw, int64_t size) {
    const T top = T(size - 1);
    pass = T((raw > 0) & (raw < top));
    // Written so that NaN lands on 0: the index must stay inside the image whatever the input.
    const T clamped = raw > 0 ? (raw < top ? raw : top) : T(0);
    const T floored = std::floor(clamped);
    cell = std::min<int64_t>(static_cast<int64_t>(floored), size - 2);
    fraction = clamped - T(cell);
  }
};

struct Sizes {
  int64_t batch, channels, source_height, source_width, height, width;
};

Sizes check(const at::Tensor& image, const at::Tensor& uv, const at::Tensor& jac, const at::Tensor& valid) {
  TORCH_CHECK(image.dim() == 4 && image.size(2) >= 2 && image.size(3) >= 2, "image must be (B, C, H_s, W_s), H_s, W_s >= 2");
  const int64_t batch = image.size(0), height = uv.size(2), width = uv.size(3);
  TORCH_CHECK(uv.dim() == 4 && uv.size(0) == batch && uv.size(1) == 2, "uv must be (B, 2, H, W)");
  TORCH_CHECK(jac.sizes() == uv.sizes(), "the position's derivative must be (B, 2, H, W) like uv");
  TORCH_CHECK(valid.sizes() == at::IntArrayRef({batch, 1, height, width}) && valid.scalar_type() == at::kBool,
              "valid must be a (B, 1, H, W) bool tensor");
  for (const at::Tensor* t : {&image, &uv, &jac, &valid}) {
    TORCH_CHECK(t->device().is_cpu() && t->is_contiguous(), "inputs must be contiguous CPU tensors");
  }
  TORCH_CHECK(uv.scalar_type() == image.scalar_type() && jac.scalar_type() == image.scalar_type(),
              "image, uv and the derivative must share one dtype");
  return {batch, image.size(1), image.size(2), image.size(3), height, width};
}

constexpr int64_t kGrainRows = 8;

// Calls body(b, plane offset of the target pixel p, u axis, v axis, pointer to the cell's C00 in channel 0) for every
// valid target pixel, rows in parallel.
template <typename T, typename Body>
void for_valid_pixels(const Sizes& n, const T* uv, const bool* valid, const T* image, Body body) {
  const int64_t pixels = n.height * n.width, source_plane = n.source_height * n.source_width;
  at::parallel_for(0, n.batch * n.height, kGrainRows, [&](int64_t begin, int64_t end) {
    for (int64_t row = begin; row < end; ++row) {
      const int64_t b = row / n.height, first = (row % n.height) * n.width;
      const T* u_row = uv + (2 * b) * pixels + first;
      const T* v_row = uv + (2 * b + 1) * pixels + first;
      const bool* valid_row = valid + b * pixels + first;
      for (int64_t x = 0; x < n.width; ++x) {
        if (!valid_row[x]) continue;
        const Axis<T> u(u_row[x], n.source_width), v(v_row[x], n.source_height);
        const T* corner = image + b * n.channels * source_plane + v.cell * n.source_width + u.cell;
        body(b, first + x, u, v, corner);
      }
    }
  });
}

at::Tensor forward(const at::Tensor& image, const at::Tensor& uv, const at::Tensor& jac, const at::Tensor& valid) {
  const Sizes n = check(image, uv, jac, valid);
  at::Tensor sens = at::zeros({n.batch, n.channels, n.height, n.width}, image.options());
  AT_DISPATCH_FLOATING_TYPES(image.scalar_type(), "warp_sensitivity_forward", [&] {
    using T = scalar_t;
    const int64_t pixels = n.height * n.width, source_plane = n.source_height * n.source_width;
    const int64_t stride = n.source_width;
    const T* j = jac.data_ptr<T>();
    T* out = sens.data_ptr<T>();
    for_valid_pixels<T>(n, uv.data_ptr<T>(), valid.data_ptr<bool>(), image.data_ptr<T>(),
                        [&](int64_t b, int64_t p, const Axis<T>& u, const Axis<T>& v, const T* corner) {
                          const T ju = j[2 * b * pixels + p], jv = j[(2 * b + 1) * pixels + p];
                          for (int64_t c = 0; c < n.channels; ++c) {
                            const T* cc = corner + c * source_plane;
                            const T diff_u = cc[1] - cc[0], diff_v = cc[stride] - cc[0];
                            const T twist = (cc[stride + 1] - cc[stride]) - diff_u;
                            out[(b * n.channels + c) * pixels + p] =
                                (diff_u + v.fraction * twist) * ju + (diff_v + u.fraction * twist) * jv;
                          }
                        });
  });
  return sens;
}

// (grad uv (B, 2, H, W), grad jac (B, 2, H, W)); zero where the warp is invalid.
std::tuple<at::Tensor, at::Tensor> backward(const at::Tensor& grad_in, const at::Tensor& image, const at::Tensor& uv,
                                            const at::Tensor& jac, const at::Tensor& valid) {
  const Sizes n = check(image, uv, jac, valid);
  const at::Tensor grad = grad_in.contiguous();
  TORCH_CHECK(grad.sizes() == at::IntArrayRef({n.batch, n.channels, n.height, n.width}) &&
                  grad.scalar_type() == image.scalar_type(),
              "the gradient must match the output");
  at::Tensor grad_uv = at::zeros_like(uv), grad_jac = at::zeros_like(jac);
  AT_DISPATCH_FLOATING_TYPES(image.scalar_type(), "warp_sensitivity_backward", [&] {
    using T = scalar_t;
    const int64_t pixels = n.height * n.width, source_plane = n.source_height * n.source_width;
    const int64_t stride = n.source_width;
    const T *j = jac.data_ptr<T>(), *g = grad.data_ptr<T>();
    T *g_uv = grad_uv.data_ptr<T>(), *g_jac = grad_jac.data_ptr<T>();
    for_valid_pixels<T>(n, uv.data_ptr<T>(), valid.data_ptr<bool>(), image.data_ptr<T>(),
                        [&](int64_t b, int64_t p, const Axis<T>& u, const Axis<T>& v, const T* corner) {
                          const int64_t at_u = 2 * b * pixels + p, at_v = (2 * b + 1) * pixels + p;
                          T sum_du = 0, sum_dv = 0, sum_twist = 0;
                          for (int64_t c = 0; c < n.channels; ++c) {
                            const T* cc = corner + c * source_plane;
                            const T up = g[(b * n.channels + c) * pixels + p];
                            const T diff_u = cc[1] - cc[0], diff_v = cc[stride] - cc[0];
                            const T twist = (cc[stride + 1] - cc[stride]) - diff_u;
                            sum_du += up * (diff_u + v.fraction * twist);
                            sum_dv += up * (diff_v + u.fraction * twist);
                            sum_twist += up * twist;
                          }
                          g_jac[at_u] = sum_du;
                          g_jac[at_v] = sum_dv;
                          // fx moves the v-derivative, fy the u-derivative, each by the twist.
                          g_uv[at_u] = u.pass * j[at_v] * sum_twist;
                          g_uv[at_v] = v.pass * j[at_u] * sum_twist;
                        });
  });
  return {grad_uv, grad_jac};
}

}  // namespace

TORCH_LIBRARY_FRAGMENT(mixdepth_kernels, library) {
  library.def("warp_sensitivity(Tensor image, Tensor uv, Tensor jac, Tensor valid) -> Tensor");
  library.def(
      "warp_sensitivity_backward(Tensor grad, Tensor image, Tensor uv, Tensor jac, Tensor valid) -> (Tensor, Tensor)");
}

TORCH_LIBRARY_IMPL(mixdepth_kernels, CPU, library) {
  library.impl("warp_sensitivity", &forward);
  library.impl("warp_sensitivity_backward", &backward);
}
