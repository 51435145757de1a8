// Fused CPU kernel of the reflect-padded 3x3 window variance (mixdepth/core/window_variance.py):
//
//     var(i) = sum_o g_o(i)^2 V(j),   g_o(i) = m_o(i) sum_k c_k(i) F_k(j) + [o = 0] L(i),   j = reflect(i + o).
//
// Eager PyTorch needs about 45 full passes over K-channel maps for the forward and backward; this kernel does the
// same arithmetic one image row at a time, with every intermediate in a row buffer that stays in L1 cache. The
// backward runs in two passes so that each thread writes only its own rows: pass A (rows i) accumulates the
// gradients of c and L, pass B (rows j) gathers those of F and V from the up to four rows i whose window reads j,
// recomputing g_o instead of storing nine maps of it.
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

// Calls body(x, reflect(x + dx)) for every column x; the interior loop has the plain shift so that it vectorises.
template <typename Body>
inline void for_columns(int64_t width, int64_t dx, Body body) {
  body(0, reflect(dx, width));
  for (int64_t x = 1; x < width - 1; ++x) body(x, x + dx);
  body(width - 1, reflect(width - 1 + dx, width));
}

template <typename scalar_t>
struct Maps {
  const scalar_t* coefs;  // (B, K, H, W)
  const scalar_t* var;    // (B, 1, H, W)
  const scalar_t* l1;     // (B, 1, H, W)
  const scalar_t* mult;   // (9, H, W)
  int64_t channels, height, width;

  const scalar_t* coef_row(int64_t b, int64_t k, int64_t y) const {
    return coefs + ((b * channels + k) * height + y) * width;
  }
  const scalar_t* var_row(int64_t b, int64_t y) const { return var + (b * height + y) * width; }
  const scalar_t* l1_row(int64_t b, int64_t y) const { return l1 + (b * height + y) * width; }
  const scalar_t* mult_row(int64_t offset, int64_t y) const { return mult + (offset * height + y) * width; }

  // g_o(y, x) for every x of row y, offset (dy, dx), into slope[0..W); field[k] is row reflect(y + dy) of F_k.
  void slope(int64_t b, int64_t y, int64_t dy, int64_t dx, const scalar_t* const* field, scalar_t* slope) const {
    for (int64_t x = 0; x < width; ++x) slope[x] = 0;
    for (int64_t k = 0; k < channels; ++k) {
      const scalar_t* c = coef_row(b, k, y);
      const scalar_t* f = field[k];
      for_columns(width, dx, [&](int64_t x, int64_t xs) { slope[x] += c[x] * f[xs]; });
    }
    const scalar_t* m = mult_row((dy + 1) * 3 + (dx + 1), y);
    for (int64_t x = 0; x < width; ++x) slope[x] *= m[x];
    if (dy == 0 && dx == 0) {
      const scalar_t* l = l1_row(b, y);
      for (int64_t x = 0; x < width; ++x) slope[x] += l[x];
    }
  }
};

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

template <typename scalar_t>
Maps<scalar_t> maps_of(const at::Tensor& coefs, const at::Tensor& var, const at::Tensor& l1, const at::Tensor& mult) {
  return Maps<scalar_t>{coefs.data_ptr<scalar_t>(), var.data_ptr<scalar_t>(), l1.data_ptr<scalar_t>(),
                        mult.data_ptr<scalar_t>(), coefs.size(1),           coefs.size(2),
                        coefs.size(3)};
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

// Per-thread row buffers: the slope, a scaled copy, the three source rows' field pointers and their formed rows.
template <typename T, typename Fields>
struct Scratch {
  std::vector<T> slope, scaled, formed, grad;
  std::vector<const T*> field;  // 3 x K pointers: source rows reflect(y - 1), y, reflect(y + 1)

  Scratch(int64_t channels, int64_t width, int64_t colours)
      : slope(width),
        scaled(width),
        formed(3 * Fields::kBufferRows * colours * width),
        grad(Fields::kGradRows * colours * width),
        field(3 * channels) {}
  T* formed_row(int64_t index, int64_t colours, int64_t width) {
    return formed.data() + index * Fields::kBufferRows * colours * width;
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
      for (int64_t dy = -1; dy <= 1; ++dy) {
        const int64_t source_row = reflect(y + dy, height);
        const T** field = scratch.field.data() + (dy + 1) * channels;
        fields.rows(b, source_row, scratch.formed_row(dy + 1, colours, width), field);
        const T* v = maps.var_row(b, source_row);
        for (int64_t dx = -1; dx <= 1; ++dx) {
          maps.slope(b, y, dy, dx, field, scratch.slope.data());
          const T* g = scratch.slope.data();
          for_columns(width, dx, [&](int64_t x, int64_t xs) { o[x] += g[x] * g[x] * v[xs]; });
        }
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
      for (int64_t dy = -1; dy <= 1; ++dy) {
        const int64_t source_row = reflect(y + dy, height);
        const T** field = scratch.field.data() + (dy + 1) * channels;
        fields.rows(b, source_row, scratch.formed_row(dy + 1, colours, width), field);
        const T* v = maps.var_row(b, source_row);
        for (int64_t dx = -1; dx <= 1; ++dx) {
          maps.slope(b, y, dy, dx, field, scratch.slope.data());
          const T* m = maps.mult_row((dy + 1) * 3 + (dx + 1), y);
          T* s = scratch.scaled.data();
          const T* g = scratch.slope.data();
          // d var / d g_o = 2 up g_o V(j); the L1 term enters g_0 with weight one, the coefficients with m_o.
          for_columns(width, dx, [&](int64_t x, int64_t xs) { s[x] = 2 * up[x] * g[x] * v[xs]; });
          if (dy == 0 && dx == 0) {
            T* gl = g_l1 + row * width;
            for (int64_t x = 0; x < width; ++x) gl[x] = s[x];
          }
          for (int64_t x = 0; x < width; ++x) s[x] *= m[x];
          for (int64_t k = 0; k < channels; ++k) {
            T* gc = g_coefs + ((b * channels + k) * height + y) * width;
            const T* f = field[k];
            for_columns(width, dx, [&](int64_t x, int64_t xs) { gc[x] += s[x] * f[xs]; });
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
        for (int64_t dy = -1; dy <= 1; ++dy) {
          if (reflect(y + dy, height) != j) continue;
          for (int64_t dx = -1; dx <= 1; ++dx) {
            maps.slope(b, y, dy, dx, field, scratch.slope.data());
            const T* m = maps.mult_row((dy + 1) * 3 + (dx + 1), y);
            T* s = scratch.scaled.data();
            const T* g = scratch.slope.data();
            for_columns(width, dx, [&](int64_t x, int64_t xs) {
              gv[xs] += up[x] * g[x] * g[x];
              s[x] = 2 * up[x] * g[x] * v[xs] * m[x];
            });
            for (int64_t k = 0; k < channels; ++k) {
              T* gf = fields.grad_row(b, k, j, scratch.grad.data());
              const T* c = maps.coef_row(b, k, y);
              for_columns(width, dx, [&](int64_t x, int64_t xs) { gf[xs] += s[x] * c[x]; });
            }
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
  at::Tensor grad_coefs = at::zeros_like(coefs);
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
  at::Tensor grad_coefs = at::zeros_like(coefs);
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
