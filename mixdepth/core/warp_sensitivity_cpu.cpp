// Fused CPU kernel of the warp of mixdepth/core/propagation.py, warp_with_sensitivity (paper eqs. 3-4): per target
// pixel, the source's bilinear colour at the warped position (zero padded, as grid_sample's bilinear "zeros" mode
// with align_corners gives it) and the colour's derivative with respect to the disparity,
//
//   s_c = (D_u + fy D_uv) ju + (D_v + fx D_uv) jv,   zero where the warp is invalid,
//
// with the cell's corner differences D_u = C01 - C00, D_v = C10 - C00, D_uv = C11 - C10 - C01 + C00, the position
// (u, v) clamped to the image, the cell (floor u, floor v) clamped to the last one, fx = u - floor u, fy = v - floor v,
// and (ju, jv) = d(u, v) / d disparity. The eager form samples the colour with grid_sample, builds the three
// difference maps of the whole image, stacks them, gathers them at the cells and combines them: about fifteen passes
// over (B, C, H, W) maps each way; here each pixel reads its four corners once for both. The backward gives the
// gradients of (u, v) (the colour's, and the sensitivity's through fx and fy; the cell index has none, and the clamp
// passes it strictly inside [0, size - 1], as torch.clamp's backward does: measured, it gives zero at both bounds)
// and of (ju, jv); the image is a constant here (the Python side keeps the eager form where it needs a gradient).
// The image may hold fewer images than the positions (a divisor of their batch): target image b reads image
// b % B_s, so the mixture's two components sample one source image without a repeated copy.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <cmath>
#include <cstdint>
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
  int64_t batch, channels, source_height, source_width, height, width, image_batch;

  // The plane offset of channel c of the source image that target image b samples: image b % image_batch (the
  // mixture's two components read one source image without a repeated copy).
  int64_t plane(int64_t b, int64_t c) const {
    return ((b % image_batch) * channels + c) * source_height * source_width;
  }
};

Sizes check(const at::Tensor& image, const at::Tensor& uv, const at::Tensor& jac, const at::Tensor& valid) {
  TORCH_CHECK(image.dim() == 4 && image.size(0) >= 1 && image.size(2) >= 2 && image.size(3) >= 2,
              "image must be (B_s, C, H_s, W_s) with H_s, W_s >= 2");
  const int64_t batch = uv.size(0), height = uv.size(2), width = uv.size(3);
  TORCH_CHECK(uv.dim() == 4 && uv.size(1) == 2 && batch % image.size(0) == 0,
              "uv must be (B, 2, H, W) with B a multiple of the image's batch B_s");
  TORCH_CHECK(jac.sizes() == uv.sizes(), "the position's derivative must be (B, 2, H, W) like uv");
  TORCH_CHECK(valid.sizes() == at::IntArrayRef({batch, 1, height, width}) && valid.scalar_type() == at::kBool,
              "valid must be a (B, 1, H, W) bool tensor");
  for (const at::Tensor* t : {&image, &uv, &jac, &valid}) {
    TORCH_CHECK(t->device().is_cpu() && t->is_contiguous(), "inputs must be contiguous CPU tensors");
  }
  TORCH_CHECK(uv.scalar_type() == image.scalar_type() && jac.scalar_type() == image.scalar_type(),
              "image, uv and the derivative must share one dtype");
  return {batch, image.size(1), image.size(2), image.size(3), height, width, image.size(0)};
}

constexpr int64_t kGrainRows = 8;

// The cell of the bilinear colour at the unclamped position with zero padding (grid_sample's bilinear "zeros" mode
// with align_corners): its fractional position, each corner's offset in the plane and whether it lies inside (a
// corner outside contributes zero); `any` is false where no corner is inside (or the position is NaN).
template <typename T>
struct ZeroPaddedCell {
  bool any = false;
  T fx = 0, fy = 0;
  int64_t offset[4] = {0, 0, 0, 0};  // C00, C01, C10, C11 relative to the plane
  bool inside[4] = {false, false, false, false};

  ZeroPaddedCell() = default;
  ZeroPaddedCell(T u, T v, int64_t height, int64_t width) {
    if (!(u > T(-1) && u < T(width) && v > T(-1) && v < T(height))) return;  // also false for NaN
    const T u0 = std::floor(u), v0 = std::floor(v);
    const int64_t x0 = static_cast<int64_t>(u0), y0 = static_cast<int64_t>(v0);
    fx = u - u0;
    fy = v - v0;
    any = true;
    for (int64_t corner = 0; corner < 4; ++corner) {
      const int64_t x = x0 + (corner & 1), y = y0 + (corner >> 1);
      inside[corner] = x >= 0 && x < width && y >= 0 && y < height;
      offset[corner] = inside[corner] ? y * width + x : 0;
    }
  }
  // The four corner values of one channel's plane, zero outside.
  void corners(const T* plane, T* value) const {
    for (int64_t corner = 0; corner < 4; ++corner) value[corner] = inside[corner] ? plane[offset[corner]] : T(0);
  }
};

// Whether the raw position lies in a cell with all four corners inside and equal to the clamped cell: the common
// case, where one set of corner loads serves the colour and the sensitivity.
// Bitwise, not short-circuit, so that a strip's test over its pixels has no branches (false for NaN).
template <typename T>
inline bool interior(T u, T v, const Sizes& n) {
  return (u >= 0) & (u < T(n.source_width - 1)) & (v >= 0) & (v < T(n.source_height - 1));
}

// One target pixel's sample: its warp's validity, whether its cell is interior, the clamped axes (the
// sensitivity's cell) and, off the interior, the zero-padded cell of the colour.
template <typename T>
struct Sample {
  bool is_valid, inner;
  Axis<T> u, v;
  ZeroPaddedCell<T> cell;

  Sample(T u_raw, T v_raw, bool valid, const Sizes& n)
      : is_valid(valid),
        inner(interior(u_raw, v_raw, n)),
        u(u_raw, n.source_width),
        v(v_raw, n.source_height),
        cell(inner ? ZeroPaddedCell<T>() : ZeroPaddedCell<T>(u_raw, v_raw, n.source_height, n.source_width)) {}
  T fx() const { return inner ? u.fraction : cell.fx; }
  T fy() const { return inner ? v.fraction : cell.fy; }
};

// Pixels per strip of the interior fast path: where every pixel of a strip lies in an interior cell (the common
// case), the strip is computed in structure-of-arrays form, which the compiler vectorises; other strips go pixel by
// pixel through Sample.
constexpr int64_t kStrip = 16;

// A strip of kStrip interior pixels: each one's C00 offset in the plane and its fractional position. The clamp is
// the identity there and the cell is floor(u), floor(v), so the values equal Sample's.
template <typename T>
struct InteriorStrip {
  int32_t at[kStrip];
  T fx[kStrip], fy[kStrip];

  // False (and nothing set) where a pixel of the strip is not interior.
  bool load(const T* __restrict__ u, const T* __restrict__ v, const Sizes& n) {
    int inner = 1;
    for (int64_t i = 0; i < kStrip; ++i) inner &= int(interior(u[i], v[i], n));
    if (!inner) return false;
    const int32_t width = static_cast<int32_t>(n.source_width);
    for (int64_t i = 0; i < kStrip; ++i) {
      const T u0 = std::floor(u[i]), v0 = std::floor(v[i]);
      fx[i] = u[i] - u0;
      fy[i] = v[i] - v0;
      at[i] = static_cast<int32_t>(v0) * width + static_cast<int32_t>(u0);
    }
    return true;
  }
};

// Calls strip_body(b, p, strip) for each strip of interior pixels starting at pixel index p and
// body(b, p, sample) for every other target pixel, rows in parallel.
template <typename T, typename StripBody, typename Body>
void for_pixels(const Sizes& n, const T* uv, const bool* valid, StripBody strip_body, Body body) {
  const int64_t pixels = n.height * n.width;
  // The strip's int32 offsets hold any plane this project samples (checked, not assumed).
  const bool strips = n.source_height * n.source_width < (int64_t(1) << 31);
  at::parallel_for(0, n.batch * n.height, kGrainRows, [&](int64_t begin, int64_t end) {
    InteriorStrip<T> strip;
    for (int64_t row = begin; row < end; ++row) {
      const int64_t b = row / n.height, first = (row % n.height) * n.width;
      const T* u_row = uv + (2 * b) * pixels + first;
      const T* v_row = uv + (2 * b + 1) * pixels + first;
      const bool* valid_row = valid + b * pixels + first;
      int64_t x = 0;
      for (; strips && x + kStrip <= n.width; x += kStrip) {
        if (strip.load(u_row + x, v_row + x, n)) {
          strip_body(b, first + x, strip);
        } else {
          for (int64_t i = x; i < x + kStrip; ++i) body(b, first + i, Sample<T>(u_row[i], v_row[i], valid_row[i], n));
        }
      }
      for (; x < n.width; ++x) body(b, first + x, Sample<T>(u_row[x], v_row[x], valid_row[x], n));
    }
  });
}

// One channel's corners C00, C01, C10, C11.
template <typename T>
struct Corners {
  T c00, c01, c10, c11;
};

// The corners of the cell at offset `at` of a plane with row stride `stride`.
template <typename T>
inline Corners<T> corners_at(const T* plane, int64_t at, int64_t stride) {
  const T* cc = plane + at;
  return {cc[0], cc[1], cc[stride], cc[stride + 1]};
}

template <typename T>
inline Corners<T> clamped_corners(const T* plane, int64_t stride, const Axis<T>& u, const Axis<T>& v) {
  return corners_at(plane, v.cell * stride + u.cell, stride);
}

// The colour of one channel from its zero-padded corners, in grid_sample's order (nw, ne, sw, se).
template <typename T>
inline T colour_of(const Corners<T>& k, T fx, T fy) {
  return (1 - fx) * (1 - fy) * k.c00 + fx * (1 - fy) * k.c01 + (1 - fx) * fy * k.c10 + fx * fy * k.c11;
}

// The sensitivity's cell terms of one channel at the clamped cell: (D_u + fy D_uv, D_v + fx D_uv, D_uv).
template <typename T>
inline void cell_derivative(const Corners<T>& k, T fx, T fy, T* out) {
  const T diff_u = k.c01 - k.c00, twist = (k.c11 - k.c10) - diff_u;
  out[0] = diff_u + fy * twist;
  out[1] = (k.c10 - k.c00) + fx * twist;
  out[2] = twist;
}

// The colour's derivative with respect to (u, v), times the upstream gradient `up`, added to (du, dv).
template <typename T>
inline void add_colour_gradient(const Corners<T>& k, T fx, T fy, T up, T& du, T& dv) {
  du += up * ((1 - fy) * (k.c01 - k.c00) + fy * (k.c11 - k.c10));
  dv += up * ((1 - fx) * (k.c10 - k.c00) + fx * (k.c11 - k.c01));
}

template <typename T>
inline Corners<T> padded_corners(const ZeroPaddedCell<T>& cell, const T* plane) {
  T value[4];
  cell.corners(plane, value);
  return {value[0], value[1], value[2], value[3]};
}

// (colour (B, C, H, W) at the position, zero padded; sensitivity (B, C, H, W), zero where invalid).
std::tuple<at::Tensor, at::Tensor> forward(const at::Tensor& image, const at::Tensor& uv, const at::Tensor& jac,
                                           const at::Tensor& valid) {
  const Sizes n = check(image, uv, jac, valid);
  at::Tensor colour = at::empty({n.batch, n.channels, n.height, n.width}, image.options());
  at::Tensor sens = at::empty_like(colour);
  AT_DISPATCH_FLOATING_TYPES(image.scalar_type(), "warp_colour_sensitivity", [&] {
    using T = scalar_t;
    const int64_t pixels = n.height * n.width;
    const T *j = jac.data_ptr<T>(), *img = image.data_ptr<T>();
    T *out_colour = colour.data_ptr<T>(), *out_sens = sens.data_ptr<T>();
    const bool* is_valid_at = valid.data_ptr<bool>();
    const auto strip_body = [&](int64_t b, int64_t p, const InteriorStrip<T>& strip) {
      const T *ju = j + 2 * b * pixels + p, *jv = j + (2 * b + 1) * pixels + p;
      const bool* ok = is_valid_at + b * pixels + p;
      const int64_t stride = n.source_width;
      for (int64_t c = 0; c < n.channels; ++c) {
        const T* plane = img + n.plane(b, c);
        T* colour_out = out_colour + (b * n.channels + c) * pixels + p;
        T* sens_out = out_sens + (b * n.channels + c) * pixels + p;
        for (int64_t i = 0; i < kStrip; ++i) {
          const Corners<T> k = corners_at(plane, strip.at[i], stride);
          colour_out[i] = colour_of(k, strip.fx[i], strip.fy[i]);
          T d[3];
          cell_derivative(k, strip.fx[i], strip.fy[i], d);
          sens_out[i] = ok[i] ? d[0] * ju[i] + d[1] * jv[i] : T(0);
        }
      }
    };
    for_pixels<T>(n, uv.data_ptr<T>(), is_valid_at, strip_body, [&](int64_t b, int64_t p, const Sample<T>& sample) {
      const auto& [is_valid, inner, u, v, cell] = sample;
      const T ju = j[2 * b * pixels + p], jv = j[(2 * b + 1) * pixels + p];
      for (int64_t c = 0; c < n.channels; ++c) {
        const T* plane = img + n.plane(b, c);
        const int64_t at = (b * n.channels + c) * pixels + p;
        const Corners<T> clamped = clamped_corners(plane, n.source_width, u, v);
        if (inner) {
          out_colour[at] = colour_of(clamped, u.fraction, v.fraction);
        } else {
          out_colour[at] = cell.any ? colour_of(padded_corners(cell, plane), cell.fx, cell.fy) : T(0);
        }
        T d[3];
        cell_derivative(clamped, u.fraction, v.fraction, d);
        out_sens[at] = is_valid ? d[0] * ju + d[1] * jv : T(0);
      }
    });
  });
  return {colour, sens};
}

// (grad uv (B, 2, H, W), grad jac (B, 2, H, W)) from those of the colour and the sensitivity.
std::tuple<at::Tensor, at::Tensor> backward(const at::Tensor& grad_colour_in, const at::Tensor& grad_sens_in,
                                            const at::Tensor& image, const at::Tensor& uv, const at::Tensor& jac,
                                            const at::Tensor& valid) {
  const Sizes n = check(image, uv, jac, valid);
  const at::Tensor grad_colour = grad_colour_in.contiguous(), grad_sens = grad_sens_in.contiguous();
  for (const at::Tensor* g : {&grad_colour, &grad_sens}) {
    TORCH_CHECK(g->sizes() == at::IntArrayRef({n.batch, n.channels, n.height, n.width}) &&
                    g->scalar_type() == image.scalar_type(),
                "the gradients must match the outputs");
  }
  at::Tensor grad_uv = at::empty_like(uv), grad_jac = at::empty_like(jac);
  AT_DISPATCH_FLOATING_TYPES(image.scalar_type(), "warp_colour_sensitivity_backward", [&] {
    using T = scalar_t;
    const int64_t pixels = n.height * n.width;
    const T *j = jac.data_ptr<T>(), *img = image.data_ptr<T>();
    const T *g_colour = grad_colour.data_ptr<T>(), *g_sens = grad_sens.data_ptr<T>();
    T *g_uv = grad_uv.data_ptr<T>(), *g_jac = grad_jac.data_ptr<T>();
    const T* uv_at = uv.data_ptr<T>();
    const bool* is_valid_at = valid.data_ptr<bool>();
    const auto strip_body = [&](int64_t b, int64_t p, const InteriorStrip<T>& strip) {
      const int64_t at_u = 2 * b * pixels + p, at_v = (2 * b + 1) * pixels + p, stride = n.source_width;
      const bool* ok = is_valid_at + b * pixels + p;
      T colour_u[kStrip] = {}, colour_v[kStrip] = {}, sum_du[kStrip] = {}, sum_dv[kStrip] = {}, sum_twist[kStrip] = {};
      for (int64_t c = 0; c < n.channels; ++c) {
        const T* plane = img + n.plane(b, c);
        const T* up_colour = g_colour + (b * n.channels + c) * pixels + p;
        const T* up_sens = g_sens + (b * n.channels + c) * pixels + p;
        for (int64_t i = 0; i < kStrip; ++i) {
          const Corners<T> k = corners_at(plane, strip.at[i], stride);
          add_colour_gradient(k, strip.fx[i], strip.fy[i], up_colour[i], colour_u[i], colour_v[i]);
          T d[3];
          cell_derivative(k, strip.fx[i], strip.fy[i], d);
          const T up = ok[i] ? up_sens[i] : T(0);
          sum_du[i] += up * d[0];
          sum_dv[i] += up * d[1];
          sum_twist[i] += up * d[2];
        }
      }
      for (int64_t i = 0; i < kStrip; ++i) {
        g_jac[at_u + i] = sum_du[i];
        g_jac[at_v + i] = sum_dv[i];
        // Interior: the clamp passes the gradient unless the position sits on the lower bound exactly.
        const T pass_u = T(uv_at[at_u + i] > 0), pass_v = T(uv_at[at_v + i] > 0);
        g_uv[at_u + i] = colour_u[i] + pass_u * j[at_v + i] * sum_twist[i];
        g_uv[at_v + i] = colour_v[i] + pass_v * j[at_u + i] * sum_twist[i];
      }
    };
    for_pixels<T>(n, uv_at, is_valid_at, strip_body, [&](int64_t b, int64_t p, const Sample<T>& sample) {
      const auto& [is_valid, inner, u, v, cell] = sample;
      const T fx = sample.fx(), fy = sample.fy();
      const int64_t at_u = 2 * b * pixels + p, at_v = (2 * b + 1) * pixels + p;
      T colour_u = 0, colour_v = 0, sum_du = 0, sum_dv = 0, sum_twist = 0;
      for (int64_t c = 0; c < n.channels; ++c) {
        const T* plane = img + n.plane(b, c);
        const int64_t at = (b * n.channels + c) * pixels + p;
        const Corners<T> clamped = clamped_corners(plane, n.source_width, u, v);
        if (inner || cell.any) {
          add_colour_gradient(inner ? clamped : padded_corners(cell, plane), fx, fy, g_colour[at], colour_u, colour_v);
        }
        if (is_valid) {
          T d[3];
          cell_derivative(clamped, u.fraction, v.fraction, d);
          const T up = g_sens[at];
          sum_du += up * d[0];
          sum_dv += up * d[1];
          sum_twist += up * d[2];
        }
      }
      g_jac[at_u] = sum_du;
      g_jac[at_v] = sum_dv;
      // fx moves the v-derivative, fy the u-derivative, each by the twist.
      g_uv[at_u] = colour_u + u.pass * j[at_v] * sum_twist;
      g_uv[at_v] = colour_v + v.pass * j[at_u] * sum_twist;
    });
  });
  return {grad_uv, grad_jac};
}

}  // namespace

TORCH_LIBRARY_FRAGMENT(mixdepth_kernels, library) {
  library.def("warp_colour_sensitivity(Tensor image, Tensor uv, Tensor jac, Tensor valid) -> (Tensor, Tensor)");
  library.def(
      "warp_colour_sensitivity_backward(Tensor grad_colour, Tensor grad_sensitivity, Tensor image, Tensor uv, "
      "Tensor jac, Tensor valid) -> (Tensor, Tensor)");
}

TORCH_LIBRARY_IMPL(mixdepth_kernels, CPU, library) {
  library.impl("warp_colour_sensitivity", &forward);
  library.impl("warp_colour_sensitivity_backward", &backward);
}
