// Row pieces of the fused window variance (window_variance_cpu.cpp): the maps, the three offsets' slopes of one window
// row, the border-column helpers and the two forms of the fields. Included by window_variance_cpu.cpp only (the
// build's flags carry a digest of every kernel file, headers included, so a change here rebuilds it).
#pragma once

#include <ATen/ATen.h>

#include <algorithm>
#include <cstdint>
#include <vector>

namespace {

inline int64_t reflect(int64_t index, int64_t size) {
  return index < 0 ? -index : (index >= size ? 2 * size - 2 - index : index);
}

template <typename T>
struct Maps {
  const T* coefs;  // (B, K, H, W)
  const T* var;    // (B, 1, H, W)
  const T* l1;     // (B, 1, H, W)
  const T* mult;   // (9, H, W)
  int64_t channels, height, width;

  const T* coef_row(int64_t b, int64_t k, int64_t y) const { return coefs + ((b * channels + k) * height + y) * width; }
  const T* var_row(int64_t b, int64_t y) const { return var + (b * height + y) * width; }
  const T* l1_row(int64_t b, int64_t y) const { return l1 + (b * height + y) * width; }
  const T* mult_row(int64_t dy, int64_t dx, int64_t y) const {
    return mult + (((dy + 1) * 3 + (dx + 1)) * height + y) * width;
  }
};

// Columns per strip of the slope loop: the three offsets' sums over k stay in registers for a strip, so the K
// coefficient and field rows are read once per strip instead of once per offset with a row buffer updated per k.
constexpr int64_t kLanes = 16;

template <typename T, int64_t N>
inline void slope_strip(int64_t x0, int64_t channels, const T* const* coef, const T* const* field, T* gm, T* g0,
                        T* gp) {
  T am[N] = {}, a0[N] = {}, ap[N] = {};
  for (int64_t k = 0; k < channels; ++k) {
    const T* __restrict__ c = coef[k] + x0;
    const T* __restrict__ f = field[k] + x0;
    for (int64_t i = 0; i < N; ++i) {
      am[i] += c[i] * f[i - 1];
      a0[i] += c[i] * f[i];
      ap[i] += c[i] * f[i + 1];
    }
  }
  for (int64_t i = 0; i < N; ++i) {
    gm[x0 + i] = am[i];
    g0[x0 + i] = a0[i];
    gp[x0 + i] = ap[i];
  }
}

// g_o(y, x) for the three offsets (dy, -1), (dy, 0), (dy, 1) of centre row y, into g[0], g[1], g[2] (rows of W):
// coef[k] is row y of c_k, field[k] row reflect(y + dy) of F_k. Each sum runs over k in ascending order, as a
// per-offset loop would.
template <typename T>
void slopes(const Maps<T>& maps, int64_t b, int64_t y, int64_t dy, const T* const* coef, const T* const* field,
            T* const* g) {
  const int64_t width = maps.width, channels = maps.channels;
  int64_t x0 = 1;
  for (; x0 + kLanes <= width - 1; x0 += kLanes) slope_strip<T, kLanes>(x0, channels, coef, field, g[0], g[1], g[2]);
  for (; x0 < width - 1; ++x0) slope_strip<T, 1>(x0, channels, coef, field, g[0], g[1], g[2]);
  for (const int64_t x : {int64_t(0), width - 1}) {  // the border columns, their neighbours reflected
    for (int64_t dx = -1; dx <= 1; ++dx) {
      const int64_t xs = reflect(x + dx, width);
      T sum = 0;
      for (int64_t k = 0; k < channels; ++k) sum += coef[k][x] * field[k][xs];
      g[dx + 1][x] = sum;
    }
  }
  for (int64_t dx = -1; dx <= 1; ++dx) {
    const T* m = maps.mult_row(dy, dx, y);
    T* row = g[dx + 1];
    for (int64_t x = 0; x < width; ++x) row[x] *= m[x];
  }
  if (dy == 0) {
    const T* l = maps.l1_row(b, y);
    for (int64_t x = 0; x < width; ++x) g[1][x] += l[x];
  }
}

// Calls body(x, dx, reflect(x + dx)) for the border columns x = 0 and W - 1 and the three offsets.
template <typename Body>
inline void for_border_columns(int64_t width, Body body) {
  for (const int64_t x : {int64_t(0), width - 1}) {
    for (int64_t dx = -1; dx <= 1; ++dx) body(x, dx, reflect(x + dx, width));
  }
}

// Calls body(x, dx) for every window centre column x and offset dx with reflect(x + dx) = xs, for a column xs that
// the interior gather (2 <= xs <= W - 3, centres x = xs - dx all interior) leaves out.
template <typename Body>
inline void for_centres_reading(int64_t xs, int64_t width, Body body) {
  for (int64_t x = std::max<int64_t>(0, xs - 2); x <= std::min(width - 1, xs + 2); ++x) {
    for (int64_t dx = -1; dx <= 1; ++dx) {
      if (reflect(x + dx, width) == xs) body(x, dx);
    }
  }
}

// The fields as stacked (B, K, H, W) maps; their gradient is a (B, K, H, W) map.
template <typename T>
struct StackedFields {
  const T* fields;
  T* grad;  // nullptr in the forward pass
  int64_t channels, height, width;

  static constexpr int64_t kBufferRows = 0;  // row buffers per field row (none: the rows are in the maps)

  // The K field rows of row r of image b (the buffer is unused).
  void rows(int64_t b, int64_t r, T* /*buffer*/, const T** out) const {
    for (int64_t k = 0; k < channels; ++k) out[k] = fields + ((b * channels + k) * height + r) * width;
  }
  // Writes the gradient of the fields at row j from its K accumulated rows.
  void store_grad_row(int64_t b, int64_t j, const T* buffer) const {
    for (int64_t k = 0; k < channels; ++k) {
      std::copy(buffer + k * width, buffer + (k + 1) * width, grad + ((b * channels + k) * height + j) * width);
    }
  }
};

// F = (s, x s, y s): F_c = s_c, F_{C + c} = x_c s_c, F_{2C + c} = y_c s_c for the C colour channels. The gradient of
// F at row j, accumulated in 3C rows, is turned into those of s (g_F0 + x g_F1 + y g_F2) and x (s g_F1).
template <typename T>
struct ProductFields {
  const T *sens, *x, *y;
  T *grad_sens, *grad_x;  // nullptr in the forward pass
  int64_t colours, height, width;

  static constexpr int64_t kBufferRows = 2;  // x s and y s per colour channel

  int64_t at(int64_t b, int64_t c, int64_t r) const { return ((b * colours + c) * height + r) * width; }

  void rows(int64_t b, int64_t r, T* buffer, const T** out) const {
    for (int64_t c = 0; c < colours; ++c) {
      const T *s = sens + at(b, c, r), *xr = x + at(b, c, r), *yr = y + at(b, c, r);
      T *xs = buffer + (2 * c) * width, *ys = buffer + (2 * c + 1) * width;
      for (int64_t i = 0; i < width; ++i) {
        xs[i] = xr[i] * s[i];
        ys[i] = yr[i] * s[i];
      }
      out[c] = s;
      out[colours + c] = xs;
      out[2 * colours + c] = ys;
    }
  }
  void store_grad_row(int64_t b, int64_t j, const T* buffer) const {
    for (int64_t c = 0; c < colours; ++c) {
      const int64_t row = at(b, c, j);
      const T *g0 = buffer + c * width, *g1 = buffer + (colours + c) * width, *g2 = buffer + (2 * colours + c) * width;
      const T *s = sens + row, *xr = x + row, *yr = y + row;
      T *gs = grad_sens + row, *gx = grad_x + row;
      for (int64_t i = 0; i < width; ++i) {
        gs[i] = g0[i] + xr[i] * g1[i] + yr[i] * g2[i];
        gx[i] = s[i] * g1[i];
      }
    }
  }
};

template <typename T>
Maps<T> maps_of(const at::Tensor& coefs, const at::Tensor& var, const at::Tensor& l1, const at::Tensor& mult) {
  return Maps<T>{coefs.data_ptr<T>(), var.data_ptr<T>(), l1.data_ptr<T>(), mult.data_ptr<T>(),
                 coefs.size(1),       coefs.size(2),     coefs.size(3)};
}

}  // namespace
