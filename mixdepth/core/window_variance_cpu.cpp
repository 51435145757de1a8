// Fused CPU kernel of the reflect-padded 3x3 window variance (mixdepth/core/window_variance.py):
//
//     var(i) = sum_o g_o(i)^2 V(j),   g_o(i) = m_o(i) sum_k c_k(i) F_k(j) + [o = 0] L(i),   j = reflect(i + o).
//
// Eager PyTorch needs about 45 full passes over K-channel maps for the forward and backward; this kernel does the
// same arithmetic one image row at a time, with every intermediate in a row buffer that stays in L1 cache. The
// backward runs in two passes so that each thread writes only its own rows: pass A (rows i) accumulates the
// gradients of c and L, pass B (rows j) gathers those of F and V from the up to four rows i whose window reads j,
// recomputing g_o instead of storing nine maps of it. The three offsets of one window row (dx = -1, 0, 1) are
// computed together, over 16-column strips whose sums stay in registers, and each gradient row is updated once per
// window row instead of once per offset; the first update assigns, so no gradient map is zero-filled first.
//
// Two forms of the fields: stacked maps F (B, K, H, W) (window_variance_forward / _backward), or, for the error
// moments, F = (s, x s, y s) formed row by row from the sensitivity s and the colours x, y (B, C, H, W), K = 3C
// (window_variance_products_forward / _backward): no stacked 3C-channel map is written or read, and the backward
// returns the gradients of s and x (through the fields) instead of those of F.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <algorithm>
#include <tuple>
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

// The fields as stacked (B, K, H, W) maps; their gradient is a (B, K, H, W) map written in place.
template <typename T>
struct StackedFields {
  const T* fields;
  T* grad;  // nullptr in the forward pass
  int64_t channels, height, width;

  static constexpr int64_t kBufferRows = 0;  // row buffers per field row (none: the rows are in the maps)
  static constexpr int64_t kGradRows = 0;

  // The K field rows of row r of image b (the buffer is unused).
  void rows(int64_t b, int64_t r, T* /*buffer*/, const T** out) const {
    for (int64_t k = 0; k < channels; ++k) out[k] = fields + ((b * channels + k) * height + r) * width;
  }
  // Where pass B accumulates the gradient of F_k at row j (its rows start at zero).
  T* grad_row(int64_t b, int64_t k, int64_t j, T* /*buffer*/) const {
    return grad + ((b * channels + k) * height + j) * width;
  }
  void start_grad_row(T* /*buffer*/) const {}
  void finish_grad_row(int64_t /*b*/, int64_t /*j*/, const T* /*buffer*/) const {}
};

// F = (s, x s, y s): F_c = s_c, F_{C + c} = x_c s_c, F_{2C + c} = y_c s_c for the C colour channels. The gradient of
// F at row j is gathered in a row buffer (3C rows), then turned into those of s (g_F0 + x g_F1 + y g_F2) and x (s
// g_F1).
template <typename T>
struct ProductFields {
  const T *sens, *x, *y;
  T *grad_sens, *grad_x;  // nullptr in the forward pass
  int64_t colours, height, width;

  static constexpr int64_t kBufferRows = 2;  // x s and y s per colour channel
  static constexpr int64_t kGradRows = 3;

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
  T* grad_row(int64_t /*b*/, int64_t k, int64_t /*j*/, T* buffer) const { return buffer + k * width; }
  void start_grad_row(T* buffer) const { std::fill(buffer, buffer + 3 * colours * width, T(0)); }
  void finish_grad_row(int64_t b, int64_t j, const T* buffer) const {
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

void check_maps(const at::Tensor& coefs, const at::Tensor& var, const at::Tensor& l1, const at::Tensor& mult) {
  TORCH_CHECK(coefs.dim() == 4, "coefs must be (B, K, H, W)");
  const int64_t batch = coefs.size(0), height = coefs.size(2), width = coefs.size(3);
  TORCH_CHECK(height >= 2 && width >= 2, "the reflect-padded window needs H, W >= 2");
  TORCH_CHECK(var.sizes() == at::IntArrayRef({batch, 1, height, width}), "disp_var must be (B, 1, H, W)");
  TORCH_CHECK(l1.sizes() == at::IntArrayRef({batch, 1, height, width}), "l1_term must be (B, 1, H, W)");
  TORCH_CHECK(mult.numel() == 9 * height * width, "multiplicity must be (9, 1, 1, H, W)");
  for (const at::Tensor* t : {&coefs, &var, &l1, &mult}) {
    TORCH_CHECK(t->device().is_cpu() && t->is_contiguous() && t->scalar_type() == coefs.scalar_type(),
                "inputs must be contiguous CPU tensors of one dtype");
  }
}

void check_colour_maps(const at::Tensor& coefs, const std::vector<at::Tensor>& maps) {
  for (const at::Tensor& t : maps) {
    TORCH_CHECK(t.dim() == 4 && t.size(0) == coefs.size(0) && 3 * t.size(1) == coefs.size(1) &&
                    t.size(2) == coefs.size(2) && t.size(3) == coefs.size(3),
                "sensitivity, x and y must be (B, C, H, W) with coefs (B, 3C, H, W)");
    TORCH_CHECK(t.device().is_cpu() && t.is_contiguous() && t.scalar_type() == coefs.scalar_type(),
                "inputs must be contiguous CPU tensors of one dtype");
  }
}

constexpr int64_t kGrainRows = 4;

// Per-thread row buffers: the three offsets' slopes and their scaled copies, the coefficient rows of the centre row,
// the field rows of the three source rows (and the rows formed for them), and a gradient buffer of the fields.
template <typename T, typename Fields>
struct Scratch {
  std::vector<T> slope, scaled, formed, grad;
  std::vector<const T*> coef, field;  // K pointers; 3 x K pointers: source rows reflect(y - 1), y, reflect(y + 1)
  T* g[3];
  T* s[3];

  Scratch(int64_t channels, int64_t width, int64_t colours)
      : slope(3 * width),
        scaled(3 * width),
        formed(3 * Fields::kBufferRows * colours * width),
        grad(Fields::kGradRows * colours * width),
        coef(channels),
        field(3 * channels) {
    for (int64_t i = 0; i < 3; ++i) {
      g[i] = slope.data() + i * width;
      s[i] = scaled.data() + i * width;
    }
  }
  T* formed_row(int64_t index, int64_t colours, int64_t width) {
    return formed.data() + index * Fields::kBufferRows * colours * width;
  }
  void coefficient_rows(const Maps<T>& maps, int64_t b, int64_t y) {
    for (int64_t k = 0; k < maps.channels; ++k) coef[k] = maps.coef_row(b, k, y);
  }
};

template <typename T, typename Fields>
void forward_rows(const Maps<T>& maps, const Fields& fields, int64_t batch, int64_t colours, T* out_data) {
  const int64_t height = maps.height, width = maps.width, channels = maps.channels;
  at::parallel_for(0, batch * height, kGrainRows, [&](int64_t begin, int64_t end) {
    Scratch<T, Fields> scratch(channels, width, colours);
    for (int64_t row = begin; row < end; ++row) {
      const int64_t b = row / height, y = row % height;
      T* o = out_data + row * width;
      scratch.coefficient_rows(maps, b, y);
      for (int64_t dy = -1; dy <= 1; ++dy) {
        const int64_t source_row = reflect(y + dy, height);
        const T** field = scratch.field.data() + (dy + 1) * channels;
        fields.rows(b, source_row, scratch.formed_row(dy + 1, colours, width), field);
        slopes(maps, b, y, dy, scratch.coef.data(), field, scratch.g);
        const T* v = maps.var_row(b, source_row);
        const T *gm = scratch.g[0], *g0 = scratch.g[1], *gp = scratch.g[2];
        for (int64_t x = 1; x < width - 1; ++x) {
          o[x] += gm[x] * gm[x] * v[x - 1];
          o[x] += g0[x] * g0[x] * v[x];
          o[x] += gp[x] * gp[x] * v[x + 1];
        }
        for_border_columns(width, [&](int64_t x, int64_t dx, int64_t xs) {
          o[x] += scratch.g[dx + 1][x] * scratch.g[dx + 1][x] * v[xs];
        });
      }
    }
  });
}

// Pass A, over the rows i of the window centres: d var(i) / d c(i) and d var(i) / d L(i).
template <typename T, typename Fields>
void backward_centres(const Maps<T>& maps, const Fields& fields, int64_t batch, int64_t colours, const T* upstream,
                      T* g_coefs, T* g_l1) {
  const int64_t height = maps.height, width = maps.width, channels = maps.channels;
  at::parallel_for(0, batch * height, kGrainRows, [&](int64_t begin, int64_t end) {
    Scratch<T, Fields> scratch(channels, width, colours);
    for (int64_t row = begin; row < end; ++row) {
      const int64_t b = row / height, y = row % height;
      const T* up = upstream + row * width;
      scratch.coefficient_rows(maps, b, y);
      for (int64_t dy = -1; dy <= 1; ++dy) {
        const int64_t source_row = reflect(y + dy, height);
        const T** field = scratch.field.data() + (dy + 1) * channels;
        fields.rows(b, source_row, scratch.formed_row(dy + 1, colours, width), field);
        slopes(maps, b, y, dy, scratch.coef.data(), field, scratch.g);
        const T* v = maps.var_row(b, source_row);
        // d var / d g_o = 2 up g_o V(j); the L1 term enters g_0 with weight one, the coefficients with m_o.
        for (int64_t dx = -1; dx <= 1; ++dx) {
          const T* g = scratch.g[dx + 1];
          T* sc = scratch.s[dx + 1];
          for (int64_t x = 1; x < width - 1; ++x) sc[x] = 2 * up[x] * g[x] * v[x + dx];
        }
        for_border_columns(width, [&](int64_t x, int64_t dx, int64_t xs) {
          scratch.s[dx + 1][x] = 2 * up[x] * scratch.g[dx + 1][x] * v[xs];
        });
        if (dy == 0) std::copy(scratch.s[1], scratch.s[1] + width, g_l1 + row * width);
        for (int64_t dx = -1; dx <= 1; ++dx) {
          const T* m = maps.mult_row(dy, dx, y);
          T* sc = scratch.s[dx + 1];
          for (int64_t x = 0; x < width; ++x) sc[x] *= m[x];
        }
        const T *sm = scratch.s[0], *s0 = scratch.s[1], *sp = scratch.s[2];
        for (int64_t k = 0; k < channels; ++k) {
          T* gc = g_coefs + ((b * channels + k) * height + y) * width;
          const T* f = field[k];
          // The first source row assigns, so the gradient needs no zero fill.
          if (dy == -1) {
            for (int64_t x = 1; x < width - 1; ++x) gc[x] = sm[x] * f[x - 1] + s0[x] * f[x] + sp[x] * f[x + 1];
          } else {
            for (int64_t x = 1; x < width - 1; ++x) gc[x] += sm[x] * f[x - 1] + s0[x] * f[x] + sp[x] * f[x + 1];
          }
          for (const int64_t x : {int64_t(0), width - 1}) {
            T sum = 0;
            for (int64_t dx = -1; dx <= 1; ++dx) sum += scratch.s[dx + 1][x] * f[reflect(x + dx, width)];
            gc[x] = dy == -1 ? sum : gc[x] + sum;
          }
        }
      }
    }
  });
}

// Pass B, over the rows j of the neighbours: gather d var(i) / d F(j) and d var(i) / d V(j) from every window centre
// row i and offset dy with reflect(i + dy) = j (at most four (i, dy) pairs, more at the borders).
template <typename T, typename Fields>
void backward_neighbours(const Maps<T>& maps, const Fields& fields, int64_t batch, int64_t colours,
                         const T* upstream, T* g_var) {
  const int64_t height = maps.height, width = maps.width, channels = maps.channels;
  at::parallel_for(0, batch * height, kGrainRows, [&](int64_t begin, int64_t end) {
    Scratch<T, Fields> scratch(channels, width, colours);
    for (int64_t row = begin; row < end; ++row) {
      const int64_t b = row / height, j = row % height;
      const T** field = scratch.field.data();
      fields.rows(b, j, scratch.formed_row(0, colours, width), field);
      fields.start_grad_row(scratch.grad.data());
      const T* v = maps.var_row(b, j);
      T* gv = g_var + row * width;
      for (int64_t y = j - 1; y <= j + 1; ++y) {
        if (y < 0 || y >= height) continue;
        const T* up = upstream + (b * height + y) * width;
        scratch.coefficient_rows(maps, b, y);
        for (int64_t dy = -1; dy <= 1; ++dy) {
          if (reflect(y + dy, height) != j) continue;
          slopes(maps, b, y, dy, scratch.coef.data(), field, scratch.g);
          // Per centre x and offset dx: up g^2 goes to V(xs), 2 up g V(xs) m_o times c(x) to F(xs), xs = r(x + dx).
          for (int64_t dx = -1; dx <= 1; ++dx) {
            const T *g = scratch.g[dx + 1], *m = maps.mult_row(dy, dx, y);
            T* sc = scratch.s[dx + 1];
            for (int64_t x = 1; x < width - 1; ++x) sc[x] = 2 * up[x] * g[x] * v[x + dx] * m[x];
          }
          for_border_columns(width, [&](int64_t x, int64_t dx, int64_t xs) {
            scratch.s[dx + 1][x] = 2 * up[x] * scratch.g[dx + 1][x] * v[xs] * maps.mult_row(dy, dx, y)[x];
          });
          const T *gm = scratch.g[0], *g0 = scratch.g[1], *gp = scratch.g[2];
          const T *sm = scratch.s[0], *s0 = scratch.s[1], *sp = scratch.s[2];
          for (int64_t xs = 2; xs < width - 2; ++xs) {
            gv[xs] += up[xs + 1] * gm[xs + 1] * gm[xs + 1] + up[xs] * g0[xs] * g0[xs] + up[xs - 1] * gp[xs - 1] * gp[xs - 1];
          }
          for (int64_t k = 0; k < channels; ++k) {
            T* gf = fields.grad_row(b, k, j, scratch.grad.data());
            const T* c = scratch.coef[k];
            for (int64_t xs = 2; xs < width - 2; ++xs) {
              gf[xs] += sm[xs + 1] * c[xs + 1] + s0[xs] * c[xs] + sp[xs - 1] * c[xs - 1];
            }
          }
          for (int64_t xs = 0; xs < width; xs = (xs == 1 && width > 4) ? width - 2 : xs + 1) {
            for_centres_reading(xs, width, [&](int64_t x, int64_t dx) {
              gv[xs] += up[x] * scratch.g[dx + 1][x] * scratch.g[dx + 1][x];
              for (int64_t k = 0; k < channels; ++k) {
                fields.grad_row(b, k, j, scratch.grad.data())[xs] += scratch.s[dx + 1][x] * scratch.coef[k][x];
              }
            });
          }
        }
      }
      fields.finish_grad_row(b, j, scratch.grad.data());
    }
  });
}

at::Tensor forward(const at::Tensor& coefs, const at::Tensor& fields, const at::Tensor& var, const at::Tensor& l1,
                   const at::Tensor& mult) {
  check_maps(coefs, var, l1, mult);
  TORCH_CHECK(coefs.sizes() == fields.sizes() && fields.is_contiguous() && fields.scalar_type() == coefs.scalar_type(),
              "coefs and fields must be equal contiguous (B, K, H, W)");
  at::Tensor out = at::zeros_like(var);
  AT_DISPATCH_FLOATING_TYPES(coefs.scalar_type(), "window_variance_forward", [&] {
    using T = scalar_t;
    const Maps<T> maps = maps_of<T>(coefs, var, l1, mult);
    const StackedFields<T> stacked{fields.data_ptr<T>(), nullptr, maps.channels, maps.height, maps.width};
    forward_rows<T>(maps, stacked, coefs.size(0), 0, out.data_ptr<T>());
  });
  return out;
}

std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor> backward(const at::Tensor& grad_var_in,
                                                                    const at::Tensor& coefs, const at::Tensor& fields,
                                                                    const at::Tensor& var, const at::Tensor& l1,
                                                                    const at::Tensor& mult) {
  check_maps(coefs, var, l1, mult);
  TORCH_CHECK(coefs.sizes() == fields.sizes() && fields.is_contiguous() && fields.scalar_type() == coefs.scalar_type(),
              "coefs and fields must be equal contiguous (B, K, H, W)");
  const at::Tensor grad_var = grad_var_in.contiguous();
  TORCH_CHECK(grad_var.sizes() == var.sizes() && grad_var.scalar_type() == var.scalar_type(),
              "the gradient must match the output");
  at::Tensor grad_coefs = at::empty_like(coefs);  // pass A assigns every element
  at::Tensor grad_fields = at::zeros_like(fields);
  at::Tensor grad_disp_var = at::zeros_like(var);
  at::Tensor grad_l1 = at::empty_like(l1);
  AT_DISPATCH_FLOATING_TYPES(coefs.scalar_type(), "window_variance_backward", [&] {
    using T = scalar_t;
    const Maps<T> maps = maps_of<T>(coefs, var, l1, mult);
    const StackedFields<T> stacked{fields.data_ptr<T>(), grad_fields.data_ptr<T>(), maps.channels, maps.height,
                                   maps.width};
    const T* upstream = grad_var.data_ptr<T>();
    backward_centres<T>(maps, stacked, coefs.size(0), 0, upstream, grad_coefs.data_ptr<T>(), grad_l1.data_ptr<T>());
    backward_neighbours<T>(maps, stacked, coefs.size(0), 0, upstream, grad_disp_var.data_ptr<T>());
  });
  return {grad_coefs, grad_fields, grad_disp_var, grad_l1};
}

at::Tensor products_forward(const at::Tensor& coefs, const at::Tensor& sens, const at::Tensor& x, const at::Tensor& y,
                            const at::Tensor& var, const at::Tensor& l1, const at::Tensor& mult) {
  check_maps(coefs, var, l1, mult);
  check_colour_maps(coefs, {sens, x, y});
  at::Tensor out = at::zeros_like(var);
  AT_DISPATCH_FLOATING_TYPES(coefs.scalar_type(), "window_variance_products_forward", [&] {
    using T = scalar_t;
    const Maps<T> maps = maps_of<T>(coefs, var, l1, mult);
    const ProductFields<T> products{sens.data_ptr<T>(), x.data_ptr<T>(), y.data_ptr<T>(), nullptr, nullptr,
                                    sens.size(1),       maps.height,     maps.width};
    forward_rows<T>(maps, products, coefs.size(0), sens.size(1), out.data_ptr<T>());
  });
  return out;
}

// (grad coefs (B, 3C, H, W), grad sens and grad x through the fields (B, C, H, W), grad disp_var, grad l1_term).
std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor, at::Tensor> products_backward(
    const at::Tensor& grad_var_in, const at::Tensor& coefs, const at::Tensor& sens, const at::Tensor& x,
    const at::Tensor& y, const at::Tensor& var, const at::Tensor& l1, const at::Tensor& mult) {
  check_maps(coefs, var, l1, mult);
  check_colour_maps(coefs, {sens, x, y});
  const at::Tensor grad_var = grad_var_in.contiguous();
  TORCH_CHECK(grad_var.sizes() == var.sizes() && grad_var.scalar_type() == var.scalar_type(),
              "the gradient must match the output");
  at::Tensor grad_coefs = at::empty_like(coefs);  // pass A assigns every element
  at::Tensor grad_sens = at::empty_like(sens), grad_x = at::empty_like(x);  // every row written by pass B
  at::Tensor grad_disp_var = at::zeros_like(var);
  at::Tensor grad_l1 = at::empty_like(l1);
  AT_DISPATCH_FLOATING_TYPES(coefs.scalar_type(), "window_variance_products_backward", [&] {
    using T = scalar_t;
    const Maps<T> maps = maps_of<T>(coefs, var, l1, mult);
    const ProductFields<T> products{sens.data_ptr<T>(),      x.data_ptr<T>(), y.data_ptr<T>(), grad_sens.data_ptr<T>(),
                                    grad_x.data_ptr<T>(),    sens.size(1),    maps.height,     maps.width};
    const T* upstream = grad_var.data_ptr<T>();
    backward_centres<T>(maps, products, coefs.size(0), sens.size(1), upstream, grad_coefs.data_ptr<T>(),
                        grad_l1.data_ptr<T>());
    backward_neighbours<T>(maps, products, coefs.size(0), sens.size(1), upstream, grad_disp_var.data_ptr<T>());
  });
  return {grad_coefs, grad_sens, grad_x, grad_disp_var, grad_l1};
}

}  // namespace

// Schemas first, then the CPU implementations: a kernel registered for the CPU key only lets Python add the shape
// rules (fake tensors) and the autograd formula, so torch.compile can keep the ops opaque.
TORCH_LIBRARY(mixdepth_kernels, library) {
  library.def(
      "window_variance_forward(Tensor coefs, Tensor fields, Tensor disp_var, Tensor l1_term, Tensor multiplicity) "
      "-> Tensor");
  library.def(
      "window_variance_backward(Tensor grad_var, Tensor coefs, Tensor fields, Tensor disp_var, Tensor l1_term, "
      "Tensor multiplicity) -> (Tensor, Tensor, Tensor, Tensor)");
  library.def(
      "window_variance_products_forward(Tensor coefs, Tensor sensitivity, Tensor x, Tensor y, Tensor disp_var, "
      "Tensor l1_term, Tensor multiplicity) -> Tensor");
  library.def(
      "window_variance_products_backward(Tensor grad_var, Tensor coefs, Tensor sensitivity, Tensor x, Tensor y, "
      "Tensor disp_var, Tensor l1_term, Tensor multiplicity) -> (Tensor, Tensor, Tensor, Tensor, Tensor)");
}

TORCH_LIBRARY_IMPL(mixdepth_kernels, CPU, library) {
  library.impl("window_variance_forward", &forward);
  library.impl("window_variance_backward", &backward);
  library.impl("window_variance_products_forward", &products_forward);
  library.impl("window_variance_products_backward", &products_backward);
}
