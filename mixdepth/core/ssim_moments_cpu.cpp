// Fused CPU kernels of the per-pixel part of the error moments (mixdepth/core/photometric.py, error_moments):
// from the window means of x, x^2 and x y they give the error mean, the coefficients of dE_i/dx_j that the window
// variance needs, and the L1 term; the backward applies SSIM's Hessian in the window statistics to the
// coefficients' gradient. Eager PyTorch runs this chain as about forty full passes over (B, C, H, W) maps, forward
// and backward; here each pixel is read once. The box filters stay outside (mixdepth/core/box_filter.py).
//
// Per pixel and channel, with the statistics z = (mx, mxx, mxy) and the target's my, myy fixed:
//   n1 = 2 mx my + C1, n2 = 2 (mxy - mx my) + C2, d1 = mx^2 + my^2 + C1, d2 = mxx - mx^2 + myy - my^2 + C2,
//   S = n1 n2 / (d1 d2), t = (1 - S) / 2, mean = sum_c [w clamp(t, 0, 1) + (1 - w) |x - y|] / C,
//   coefs = k (dS/dmx, 2 dS/dmxx, dS/dmxy) with k = -w / (2 C) [0 < t < 1], l1 = (1 - w) / C sum_c sign(x - y) s.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <algorithm>
#include <array>
#include <tuple>

namespace {

constexpr double kC1 = 0.01 * 0.01;
constexpr double kC2 = 0.03 * 0.03;

template <typename T>
using Vec3 = std::array<T, 3>;

template <typename T>
inline T dot(const Vec3<T>& a, const Vec3<T>& b) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

// SSIM and its gradient and Hessian-vector product in z = (mx, mxx, mxy), from S = N / D with N = n1 n2, D = d1 d2.
template <typename T>
struct Ssim {
  T s, denominator;
  Vec3<T> grad_n1, grad_n2, grad_d1, grad_d2, grad_n, grad_d, grad;
  T n1, n2, d1, d2;

  Ssim(T mx, T my, T mxx, T myy, T mxy) {
    n1 = 2 * mx * my + T(kC1);
    n2 = 2 * (mxy - mx * my) + T(kC2);
    d1 = mx * mx + my * my + T(kC1);
    d2 = (mxx - mx * mx) + (myy - my * my) + T(kC2);
    denominator = d1 * d2;
    s = n1 * n2 / denominator;
    grad_n1 = {2 * my, 0, 0};
    grad_n2 = {-2 * my, 0, 2};
    grad_d1 = {2 * mx, 0, 0};
    grad_d2 = {-2 * mx, 1, 0};
    for (int r = 0; r < 3; ++r) {
      grad_n[r] = n2 * grad_n1[r] + n1 * grad_n2[r];
      grad_d[r] = d2 * grad_d1[r] + d1 * grad_d2[r];
      grad[r] = (grad_n[r] - s * grad_d[r]) / denominator;
    }
  }

  // H_S q = (H_N q - S H_D q - grad_S (grad_D . q) - grad_D (grad_S . q)) / D, where N's and D's factors are
  // linear in z except d1 and d2, whose second derivatives in mx are 2 and -2.
  Vec3<T> hessian_times(const Vec3<T>& q) const {
    const T n1q = dot(grad_n1, q), n2q = dot(grad_n2, q), d1q = dot(grad_d1, q), d2q = dot(grad_d2, q);
    const T dq = dot(grad_d, q), sq = dot(grad, q);
    Vec3<T> out;
    for (int r = 0; r < 3; ++r) {
      const T hn = grad_n1[r] * n2q + grad_n2[r] * n1q;
      T hd = grad_d1[r] * d2q + grad_d2[r] * d1q;
      if (r == 0) hd += (2 * d2 - 2 * d1) * q[0];
      out[r] = (hn - s * hd - grad[r] * dq - grad_d[r] * sq) / denominator;
    }
    return out;
  }
};

template <typename T>
inline T sign(T value) {
  return T((value > 0) - (value < 0));
}

struct Shape {
  int64_t batch, channels, pixels;
};

Shape check(const std::vector<at::Tensor>& maps, const at::Tensor& like) {
  TORCH_CHECK(like.dim() == 4, "x must be (B, C, H, W)");
  for (const at::Tensor& t : maps) {
    TORCH_CHECK(t.sizes() == like.sizes() && t.is_contiguous() && t.device().is_cpu() &&
                    t.scalar_type() == like.scalar_type(),
                "the maps must be contiguous CPU tensors of x's shape and dtype");
  }
  return {like.size(0), like.size(1), like.size(2) * like.size(3)};
}

// Calls body(b, p0, p1) over blocks of at most kBlock pixels of each image, in parallel.
constexpr int64_t kBlock = 2048;

template <typename Body>
void for_blocks(int64_t batch, int64_t pixels, Body body) {
  const int64_t blocks = (pixels + kBlock - 1) / kBlock;
  at::parallel_for(0, batch * blocks, 1, [&](int64_t begin, int64_t end) {
    for (int64_t task = begin; task < end; ++task) {
      const int64_t b = task / blocks, p0 = (task % blocks) * kBlock;
      body(b, p0, std::min(pixels, p0 + kBlock));
    }
  });
}

// The pixel loops, over one block of one channel's pixels. Two things make GCC vectorise them (checked with
// -fopt-info-vec; the backward became three times faster): restrict-qualified pointers and the scalars by value (in
// the dispatch lambdas an output might alias an input or a captured scalar), and conditions written as products
// instead of branches.
template <typename T>
void forward_pixels(int64_t n, T w, T inv_c, const T* __restrict__ x, const T* __restrict__ s,
                    const T* __restrict__ y, const T* __restrict__ mx, const T* __restrict__ my,
                    const T* __restrict__ mxx, const T* __restrict__ myy, const T* __restrict__ mxy,
                    T* __restrict__ mean, T* __restrict__ l1, T* __restrict__ coef_mx, T* __restrict__ coef_mxx,
                    T* __restrict__ coef_mxy) {
  for (int64_t p = 0; p < n; ++p) {
    const Ssim<T> ssim(mx[p], my[p], mxx[p], myy[p], mxy[p]);
    const T t = (1 - ssim.s) / 2, diff = x[p] - y[p];
    const T inside = T((t > 0) & (t < 1));  // products, not branches: a conditional keeps the loop scalar
    mean[p] += w * (inside * t + T(t >= 1)) + (1 - w) * std::abs(diff);  // clamp(t, 0, 1); NaN stays NaN
    l1[p] += sign(diff) * s[p];
    const T k = inside * (-w * inv_c / 2);
    coef_mx[p] = k * ssim.grad[0];
    coef_mxx[p] = 2 * k * ssim.grad[1];
    coef_mxy[p] = k * ssim.grad[2];
  }
}

template <typename T>
void backward_pixels(int64_t n, T w, T inv_c, const T* __restrict__ x, const T* __restrict__ s,
                     const T* __restrict__ y, const T* __restrict__ mx, const T* __restrict__ my,
                     const T* __restrict__ mxx, const T* __restrict__ myy, const T* __restrict__ mxy,
                     const T* __restrict__ g_mean, const T* __restrict__ g_l1, const T* __restrict__ g_coef_mx,
                     const T* __restrict__ g_coef_mxx, const T* __restrict__ g_coef_mxy,
                     const T* __restrict__ g_s_fields, const T* __restrict__ g_x_fields, T* __restrict__ g_x,
                     T* __restrict__ g_s, T* __restrict__ g_mx, T* __restrict__ g_mxx, T* __restrict__ g_mxy) {
  for (int64_t p = 0; p < n; ++p) {
    const Ssim<T> ssim(mx[p], my[p], mxx[p], myy[p], mxy[p]);
    const T t = (1 - ssim.s) / 2, diff = x[p] - y[p], sgn = sign(diff);
    // The mean: through the clamped SSIM term (torch's clamp passes the gradient strictly inside (0, 1); at t = 0,
    // S's maximum, its gradient is zero anyway) and the L1 term; the coefficients: k H_S (g_const, 2 g_x, g_y), k
    // constant where it is not zero.
    const T inside = T((t > 0) & (t < 1));
    const T mean_scale = inside * (-g_mean[p] * w * inv_c / 2);
    const T k = inside * (-w * inv_c / 2);
    const Vec3<T> hq = ssim.hessian_times({g_coef_mx[p], 2 * g_coef_mxx[p], g_coef_mxy[p]});
    g_mx[p] = mean_scale * ssim.grad[0] + k * hq[0];
    g_mxx[p] = mean_scale * ssim.grad[1] + k * hq[1];
    g_mxy[p] = mean_scale * ssim.grad[2] + k * hq[2];
    g_x[p] = g_mean[p] * (1 - w) * inv_c * sgn + g_x_fields[p];
    g_s[p] = g_l1[p] * (1 - w) * inv_c * sgn + g_s_fields[p];
  }
}

// (mean (B, 1, H, W), coefs (B, 3C, H, W), l1 (B, 1, H, W)).
std::tuple<at::Tensor, at::Tensor, at::Tensor> coefficients(const at::Tensor& x, const at::Tensor& sens,
                                                           const at::Tensor& y, const at::Tensor& mx,
                                                           const at::Tensor& my, const at::Tensor& mxx,
                                                           const at::Tensor& myy, const at::Tensor& mxy,
                                                           double ssim_weight) {
  const Shape shape = check({x, sens, y, mx, my, mxx, myy, mxy}, x);
  const int64_t batch = shape.batch, channels = shape.channels, pixels = shape.pixels;
  at::Tensor mean = at::empty({batch, 1, x.size(2), x.size(3)}, x.options());
  at::Tensor l1 = at::empty_like(mean);
  at::Tensor coefs = at::empty({batch, 3 * channels, x.size(2), x.size(3)}, x.options());
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "ssim_moment_coefficients", [&] {
    using T = scalar_t;
    const T w = T(ssim_weight), inv_c = T(1) / T(channels);
    const T *px = x.data_ptr<T>(), *ps = sens.data_ptr<T>(), *py = y.data_ptr<T>(), *pmx = mx.data_ptr<T>(),
            *pmy = my.data_ptr<T>(), *pmxx = mxx.data_ptr<T>(), *pmyy = myy.data_ptr<T>(), *pmxy = mxy.data_ptr<T>();
    T *pmean = mean.data_ptr<T>(), *pl1 = l1.data_ptr<T>(), *pcoefs = coefs.data_ptr<T>();
    for_blocks(batch, pixels, [&](int64_t b, int64_t p0, int64_t p1) {
      T* mean_row = pmean + b * pixels;
      T* l1_row = pl1 + b * pixels;
      for (int64_t p = p0; p < p1; ++p) mean_row[p] = l1_row[p] = 0;
      // Channels outside, pixels inside (forward_pixels).
      for (int64_t c = 0; c < channels; ++c) {
        const int64_t row = (b * channels + c) * pixels, out = (b * 3 * channels + c) * pixels;
        const int64_t step = channels * pixels;
        forward_pixels<T>(p1 - p0, w, inv_c, px + row + p0, ps + row + p0, py + row + p0, pmx + row + p0,
                          pmy + row + p0, pmxx + row + p0, pmyy + row + p0, pmxy + row + p0, mean_row + p0,
                          l1_row + p0, pcoefs + out + p0, pcoefs + out + step + p0, pcoefs + out + 2 * step + p0);
      }
      for (int64_t p = p0; p < p1; ++p) {
        mean_row[p] *= inv_c;
        l1_row[p] *= (1 - w) * inv_c;
      }
    });
  });
  return {mean, coefs, l1};
}

// Gradients of x, of the sensitivity s and of the statistics (B, 3C, H, W) as (mx, mxx, mxy), from those of the
// mean, of the coefficients, of the L1 term and what the window variance's fields (s, x s, y s) give s and x
// (window_variance_products_backward).
std::tuple<at::Tensor, at::Tensor, at::Tensor> coefficients_backward(
    const at::Tensor& grad_mean_in, const at::Tensor& grad_coefs_in, const at::Tensor& grad_s_fields_in,
    const at::Tensor& grad_x_fields_in, const at::Tensor& grad_l1_in, const at::Tensor& x, const at::Tensor& sens,
    const at::Tensor& y, const at::Tensor& mx, const at::Tensor& my, const at::Tensor& mxx, const at::Tensor& myy,
    const at::Tensor& mxy, double ssim_weight) {
  const Shape shape = check({x, sens, y, mx, my, mxx, myy, mxy}, x);
  const int64_t batch = shape.batch, channels = shape.channels, pixels = shape.pixels;
  const at::Tensor grad_mean = grad_mean_in.contiguous(), grad_l1 = grad_l1_in.contiguous();
  const at::Tensor grad_coefs = grad_coefs_in.contiguous();
  const at::Tensor grad_s_fields = grad_s_fields_in.contiguous(), grad_x_fields = grad_x_fields_in.contiguous();
  TORCH_CHECK(grad_mean.numel() == batch * pixels && grad_l1.numel() == batch * pixels, "per-pixel gradients");
  TORCH_CHECK(grad_coefs.numel() == 3 * x.numel(), "3C-channel coefficient gradients");
  TORCH_CHECK(grad_s_fields.sizes() == x.sizes() && grad_x_fields.sizes() == x.sizes(), "the fields' gradients");
  at::Tensor grad_x = at::empty_like(x), grad_s = at::empty_like(x);
  at::Tensor grad_stats = at::empty({batch, 3 * channels, x.size(2), x.size(3)}, x.options());
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "ssim_moment_coefficients_backward", [&] {
    using T = scalar_t;
    const T w = T(ssim_weight), inv_c = T(1) / T(channels);
    const T *px = x.data_ptr<T>(), *ps = sens.data_ptr<T>(), *py = y.data_ptr<T>(), *pmx = mx.data_ptr<T>(),
            *pmy = my.data_ptr<T>(), *pmxx = mxx.data_ptr<T>(), *pmyy = myy.data_ptr<T>(), *pmxy = mxy.data_ptr<T>();
    const T *gmean = grad_mean.data_ptr<T>(), *gl1 = grad_l1.data_ptr<T>(), *gcoefs = grad_coefs.data_ptr<T>(),
            *gsf = grad_s_fields.data_ptr<T>(), *gxf = grad_x_fields.data_ptr<T>();
    T *gx = grad_x.data_ptr<T>(), *gs = grad_s.data_ptr<T>(), *gstats = grad_stats.data_ptr<T>();
    for_blocks(batch, pixels, [&](int64_t b, int64_t p0, int64_t p1) {
      for (int64_t c = 0; c < channels; ++c) {
        const int64_t row = (b * channels + c) * pixels, step = channels * pixels;
        const int64_t wide_row = (b * 3 * channels + c) * pixels;
        const int64_t gi = b * pixels + p0, at = row + p0, wide = wide_row + p0;
        backward_pixels<T>(p1 - p0, w, inv_c, px + at, ps + at, py + at, pmx + at, pmy + at, pmxx + at, pmyy + at,
                           pmxy + at, gmean + gi, gl1 + gi, gcoefs + wide, gcoefs + wide + step,
                           gcoefs + wide + 2 * step, gsf + at, gxf + at, gx + at, gs + at, gstats + wide,
                           gstats + wide + step, gstats + wide + 2 * step);
      }
    });
  });
  return {grad_x, grad_s, grad_stats};
}

}  // namespace

TORCH_LIBRARY_FRAGMENT(mixdepth_kernels, library) {
  library.def(
      "ssim_moment_coefficients(Tensor x, Tensor sensitivity, Tensor y, Tensor mx, Tensor my, Tensor mxx, "
      "Tensor myy, Tensor mxy, float ssim_weight) -> (Tensor, Tensor, Tensor)");
  library.def(
      "ssim_moment_coefficients_backward(Tensor grad_mean, Tensor grad_coefs, Tensor grad_sensitivity_fields, "
      "Tensor grad_x_fields, Tensor grad_l1, "
      "Tensor x, Tensor sensitivity, Tensor y, Tensor mx, Tensor my, Tensor mxx, Tensor myy, Tensor mxy, "
      "float ssim_weight) -> (Tensor, Tensor, Tensor)");
}

TORCH_LIBRARY_IMPL(mixdepth_kernels, CPU, library) {
  library.impl("ssim_moment_coefficients", &coefficients);
  library.impl("ssim_moment_coefficients_backward", &coefficients_backward);
}
