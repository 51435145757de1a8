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
      // Channels outside, pixels inside: the inner loop is branch-free and vectorises.
      for (int64_t c = 0; c < channels; ++c) {
        const int64_t row = (b * channels + c) * pixels, out = (b * 3 * channels + c) * pixels;
        for (int64_t p = p0; p < p1; ++p) {
          const int64_t at = row + p;
          const Ssim<T> ssim(pmx[at], pmy[at], pmxx[at], pmyy[at], pmxy[at]);
          const T t = (1 - ssim.s) / 2, diff = px[at] - py[at];
          mean_row[p] += w * std::min(std::max(t, T(0)), T(1)) + (1 - w) * std::abs(diff);
          l1_row[p] += sign(diff) * ps[at];
          const T k = (t > 0 && t < 1) ? -w * inv_c / 2 : T(0);
          pcoefs[out + p] = k * ssim.grad[0];
          pcoefs[out + channels * pixels + p] = 2 * k * ssim.grad[1];
          pcoefs[out + 2 * channels * pixels + p] = k * ssim.grad[2];
        }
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
// mean, of the coefficients, of the window variance's fields (s, x s, y s) and of the L1 term.
std::tuple<at::Tensor, at::Tensor, at::Tensor> coefficients_backward(
    const at::Tensor& grad_mean_in, const at::Tensor& grad_coefs_in, const at::Tensor& grad_fields_in,
    const at::Tensor& grad_l1_in, const at::Tensor& x, const at::Tensor& sens, const at::Tensor& y,
    const at::Tensor& mx, const at::Tensor& my, const at::Tensor& mxx, const at::Tensor& myy, const at::Tensor& mxy,
    double ssim_weight) {
  const Shape shape = check({x, sens, y, mx, my, mxx, myy, mxy}, x);
  const int64_t batch = shape.batch, channels = shape.channels, pixels = shape.pixels;
  const at::Tensor grad_mean = grad_mean_in.contiguous(), grad_l1 = grad_l1_in.contiguous();
  const at::Tensor grad_coefs = grad_coefs_in.contiguous(), grad_fields = grad_fields_in.contiguous();
  TORCH_CHECK(grad_mean.numel() == batch * pixels && grad_l1.numel() == batch * pixels, "per-pixel gradients");
  TORCH_CHECK(grad_coefs.numel() == 3 * x.numel() && grad_fields.numel() == 3 * x.numel(), "3C-channel gradients");
  at::Tensor grad_x = at::empty_like(x), grad_s = at::empty_like(x);
  at::Tensor grad_stats = at::empty({batch, 3 * channels, x.size(2), x.size(3)}, x.options());
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "ssim_moment_coefficients_backward", [&] {
    using T = scalar_t;
    const T w = T(ssim_weight), inv_c = T(1) / T(channels);
    const T *px = x.data_ptr<T>(), *ps = sens.data_ptr<T>(), *py = y.data_ptr<T>(), *pmx = mx.data_ptr<T>(),
            *pmy = my.data_ptr<T>(), *pmxx = mxx.data_ptr<T>(), *pmyy = myy.data_ptr<T>(), *pmxy = mxy.data_ptr<T>();
    const T *gmean = grad_mean.data_ptr<T>(), *gl1 = grad_l1.data_ptr<T>(), *gcoefs = grad_coefs.data_ptr<T>(),
            *gfields = grad_fields.data_ptr<T>();
    T *gx = grad_x.data_ptr<T>(), *gs = grad_s.data_ptr<T>(), *gstats = grad_stats.data_ptr<T>();
    for_blocks(batch, pixels, [&](int64_t b, int64_t p0, int64_t p1) {
      for (int64_t c = 0; c < channels; ++c) {
        const int64_t row = (b * channels + c) * pixels, step = channels * pixels;
        const int64_t wide_row = (b * 3 * channels + c) * pixels;
        for (int64_t p = p0; p < p1; ++p) {
          const int64_t at = row + p, wide = wide_row + p, index = b * pixels + p;
          const Ssim<T> ssim(pmx[at], pmy[at], pmxx[at], pmyy[at], pmxy[at]);
          const T t = (1 - ssim.s) / 2, diff = px[at] - py[at], sgn = sign(diff);
          // The mean: through the clamped SSIM term (torch's clamp passes the gradient on the closed interval)
          // and the L1 term; the coefficients: k H_S (g_const, 2 g_x, g_y), k constant where it is not zero.
          const T mean_scale = (t >= 0 && t <= 1) ? -gmean[index] * w * inv_c / 2 : T(0);
          const T k = (t > 0 && t < 1) ? -w * inv_c / 2 : T(0);
          const Vec3<T> q = {gcoefs[wide], 2 * gcoefs[wide + step], gcoefs[wide + 2 * step]};
          const Vec3<T> hq = ssim.hessian_times(q);
          for (int r = 0; r < 3; ++r) gstats[wide + r * step] = mean_scale * ssim.grad[r] + k * hq[r];
          const T g_plain = gfields[wide], g_times_x = gfields[wide + step], g_times_y = gfields[wide + 2 * step];
          gx[at] = gmean[index] * (1 - w) * inv_c * sgn + g_times_x * ps[at];
          gs[at] = gl1[index] * (1 - w) * inv_c * sgn + g_plain + g_times_x * px[at] + g_times_y * py[at];
        }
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
      "ssim_moment_coefficients_backward(Tensor grad_mean, Tensor grad_coefs, Tensor grad_fields, Tensor grad_l1, "
      "Tensor x, Tensor sensitivity, Tensor y, Tensor mx, Tensor my, Tensor mxx, Tensor myy, Tensor mxy, "
      "float ssim_weight) -> (Tensor, Tensor, Tensor)");
}

TORCH_LIBRARY_IMPL(mixdepth_kernels, CPU, library) {
  library.impl("ssim_moment_coefficients", &coefficients);
  library.impl("ssim_moment_coefficients_backward", &coefficients_backward);
}
