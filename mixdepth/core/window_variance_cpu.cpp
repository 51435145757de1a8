// Fused CPU kernel of the reflect-padded 3x3 window variance (mixdepth/core/window_variance.py):
//
//     var(i) = sum_o g_o(i)^2 V(j),   g_o(i) = m_o(i) sum_k c_k(i) F_k(j) + [o = 0] L(i),   j = reflect(i + o).
//
// Eager PyTorch needs about 45 full passes over K-channel maps for the forward and backward; this kernel does the
// same arithmetic one image row at a time, with every intermediate in a row buffer that stays in L1 cache. The
// backward is one pass over the window centre rows i: each (i, window row) computes its three offsets' slopes g_o
// once and gives the gradients of c and L at row i and those of F and V at the neighbour row j = reflect(i + dy),
// accumulated in a ring of three row buffers and written once complete. Rows run in chunks of a fixed size (so the
// order of every sum is the same on any number of threads); the rows that two chunks share (at most four per chunk)
// are summed after the parallel pass. The three offsets of one window row (dx = -1, 0, 1) are computed together,
// over 16-column strips whose sums stay in registers.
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

#include "window_variance_rows.h"

namespace {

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
// the field rows of the three source rows (and the rows formed for them).
template <typename T, typename Fields>
struct Scratch {
  std::vector<T> slope, scaled, formed;
  std::vector<const T*> coef, field;  // K pointers; 3 x K pointers: source rows reflect(y - 1), y, reflect(y + 1)
  T* g[3];
  T* s[3];

  Scratch(int64_t channels, int64_t width, int64_t colours)
      : slope(3 * width),
        scaled(3 * width),
        formed(3 * Fields::kBufferRows * colours * width),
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

// Calls body(scratch, row, b, y, dy, source_row, field) for window centre row `row` (image b, row y) and each window
// row dy, once the three offsets' slopes of (y, dy) are in scratch.g; field holds the K field rows of source row
// reflect(y + dy).
template <typename T, typename Fields, typename Body>
void window_rows(const Maps<T>& maps, const Fields& fields, int64_t colours, Scratch<T, Fields>& scratch, int64_t row,
                 Body body) {
  const int64_t height = maps.height, width = maps.width, channels = maps.channels;
  const int64_t b = row / height, y = row % height;
  scratch.coefficient_rows(maps, b, y);
  for (int64_t dy = -1; dy <= 1; ++dy) {
    const int64_t source_row = reflect(y + dy, height);
    const T** field = scratch.field.data() + (dy + 1) * channels;
    fields.rows(b, source_row, scratch.formed_row(dy + 1, colours, width), field);
    slopes(maps, b, y, dy, scratch.coef.data(), field, scratch.g);
    body(scratch, row, b, y, dy, source_row, field);
  }
}

// window_rows for every window centre row, rows in parallel (one Scratch per chunk).
template <typename T, typename Fields, typename Body>
void for_window_rows(const Maps<T>& maps, const Fields& fields, int64_t batch, int64_t colours, Body body) {
  at::parallel_for(0, batch * maps.height, kGrainRows, [&](int64_t begin, int64_t end) {
    Scratch<T, Fields> scratch(maps.channels, maps.width, colours);
    for (int64_t row = begin; row < end; ++row) window_rows<T>(maps, fields, colours, scratch, row, body);
  });
}

template <typename T, typename Fields>
void forward_rows(const Maps<T>& maps, const Fields& fields, int64_t batch, int64_t colours, T* out_data) {
  const int64_t width = maps.width;
  for_window_rows<T>(maps, fields, batch, colours,
                     [&](auto& scratch, int64_t row, int64_t b, int64_t, int64_t, int64_t source_row, const T**) {
                       T* o = out_data + row * width;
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
                     });
}

// Rows per chunk of the backward pass: fixed, so that the partition, and with it the order of each sum, does not
// depend on the number of threads.
constexpr int64_t kChunkRows = 64;

// The gradient rows a chunk of centre rows gives to the neighbour rows: the fields' K rows and the variance's one
// per row, in a ring of three (rows r - 1, r, r + 1 while centre row r runs).
template <typename T>
struct NeighbourRing {
  std::vector<T> rows;
  int64_t row_size;

  NeighbourRing(int64_t channels, int64_t width) : rows(3 * (channels + 1) * width), row_size((channels + 1) * width) {}
  T* operator[](int64_t row) { return rows.data() + ((row % 3 + 3) % 3) * row_size; }  // row may be -1
  void clear(int64_t row) { std::fill((*this)[row], (*this)[row] + row_size, T(0)); }
};

// One (centre row, window row) of the backward: the gradients of c and L at the centre row y (the first window row
// assigns, so no map is zero-filled) and those of F and V at the neighbour row j = reflect(y + dy), added to `into`
// (K field rows, then the variance's).
template <typename T, typename Fields>
void backward_window_row(const Maps<T>& maps, Scratch<T, Fields>& scratch, int64_t row, int64_t b, int64_t y,
                         int64_t dy, int64_t source_row, const T** field, const T* upstream, T* g_coefs, T* g_l1,
                         T* into) {
  const int64_t height = maps.height, width = maps.width, channels = maps.channels;
  const T* up = upstream + row * width;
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
  const T *gm = scratch.g[0], *g0 = scratch.g[1], *gp = scratch.g[2];
  // The centre row: d var(i) / d c(i), from the field rows of j.
  for (int64_t k = 0; k < channels; ++k) {
    T* gc = g_coefs + ((b * channels + k) * height + y) * width;
    const T* f = field[k];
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
  // The neighbour row j: per centre x and offset dx, up g^2 goes to V(xs) and 2 up g V(xs) m_o c(x) to F(xs),
  // xs = reflect(x + dx), gathered per column xs.
  T* gv = into + channels * width;
  for (int64_t xs = 2; xs < width - 2; ++xs) {
    gv[xs] += up[xs + 1] * gm[xs + 1] * gm[xs + 1] + up[xs] * g0[xs] * g0[xs] + up[xs - 1] * gp[xs - 1] * gp[xs - 1];
  }
  for (int64_t k = 0; k < channels; ++k) {
    T* gf = into + k * width;
    const T* c = scratch.coef[k];
    for (int64_t xs = 2; xs < width - 2; ++xs) {
      gf[xs] += sm[xs + 1] * c[xs + 1] + s0[xs] * c[xs] + sp[xs - 1] * c[xs - 1];
    }
  }
  for (int64_t xs = 0; xs < width; xs = (xs == 1 && width > 4) ? width - 2 : xs + 1) {
    for_centres_reading(xs, width, [&](int64_t x, int64_t dx) {
      gv[xs] += up[x] * scratch.g[dx + 1][x] * scratch.g[dx + 1][x];
      for (int64_t k = 0; k < channels; ++k) into[k * width + xs] += scratch.s[dx + 1][x] * scratch.coef[k][x];
    });
  }
}

// The whole backward: gradients of c and L (every element assigned), F (through fields.store_grad_row) and V.
template <typename T, typename Fields>
void backward_rows(const Maps<T>& maps, const Fields& fields, int64_t batch, int64_t colours, const T* upstream,
                   T* g_coefs, T* g_l1, T* g_var) {
  const int64_t height = maps.height, width = maps.width, channels = maps.channels;
  const int64_t rows = batch * height, chunks = (rows + kChunkRows - 1) / kChunkRows;
  const int64_t row_size = (channels + 1) * width;
  const auto store = [&](int64_t row, const T* buffer) {
    fields.store_grad_row(row / height, row % height, buffer);
    std::copy(buffer + channels * width, buffer + row_size, g_var + row * width);
  };
  // Rows begin - 1, begin, end - 1 and end of each chunk also take contributions from a neighbouring chunk.
  std::vector<T> shared(chunks * 4 * row_size);
  std::vector<int64_t> shared_row(chunks * 4, -1);
  at::parallel_for(0, chunks, 1, [&](int64_t first_chunk, int64_t last_chunk) {
    Scratch<T, Fields> scratch(channels, width, colours);
    NeighbourRing<T> ring(channels, width);
    for (int64_t chunk = first_chunk; chunk < last_chunk; ++chunk) {
      const int64_t begin = chunk * kChunkRows, end = std::min(rows, begin + kChunkRows);
      int64_t count = 0;
      const auto complete = [&](int64_t row) {  // row holds every contribution of this chunk
        if (row < 0 || row >= rows) return;
        if (row > begin && row < end - 1) return store(row, ring[row]);
        std::copy(ring[row], ring[row] + row_size, shared.data() + (chunk * 4 + count) * row_size);
        shared_row[chunk * 4 + count++] = row;
      };
      ring.clear(begin - 1);
      ring.clear(begin);
      for (int64_t row = begin; row < end; ++row) {
        ring.clear(row + 1);
        window_rows<T>(maps, fields, colours, scratch, row,
                       [&](auto& s, int64_t r, int64_t b, int64_t y, int64_t dy, int64_t source_row, const T** f) {
                         backward_window_row<T>(maps, s, r, b, y, dy, source_row, f, upstream, g_coefs, g_l1,
                                                ring[b * height + source_row]);
                       });
        complete(row - 1);
      }
      complete(end - 1);
      complete(end);
    }
  });
  // The shared rows, summed in chunk order and written once.
  std::vector<int64_t> order;
  for (int64_t i = 0; i < chunks * 4; ++i) {
    if (shared_row[i] >= 0) order.push_back(i);
  }
  std::stable_sort(order.begin(), order.end(), [&](int64_t a, int64_t b) { return shared_row[a] < shared_row[b]; });
  std::vector<T> sum(row_size);
  for (size_t i = 0; i < order.size();) {
    const int64_t row = shared_row[order[i]];
    std::fill(sum.begin(), sum.end(), T(0));
    for (; i < order.size() && shared_row[order[i]] == row; ++i) {
      const T* part = shared.data() + order[i] * row_size;
      for (int64_t e = 0; e < row_size; ++e) sum[e] += part[e];
    }
    store(row, sum.data());
  }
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
  // Every element of each gradient is assigned once (backward_rows).
  at::Tensor grad_coefs = at::empty_like(coefs), grad_fields = at::empty_like(fields);
  at::Tensor grad_disp_var = at::empty_like(var), grad_l1 = at::empty_like(l1);
  AT_DISPATCH_FLOATING_TYPES(coefs.scalar_type(), "window_variance_backward", [&] {
    using T = scalar_t;
    const Maps<T> maps = maps_of<T>(coefs, var, l1, mult);
    const StackedFields<T> stacked{fields.data_ptr<T>(), grad_fields.data_ptr<T>(), maps.channels, maps.height,
                                   maps.width};
    backward_rows<T>(maps, stacked, coefs.size(0), 0, grad_var.data_ptr<T>(), grad_coefs.data_ptr<T>(),
                     grad_l1.data_ptr<T>(), grad_disp_var.data_ptr<T>());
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
  // Every element of each gradient is assigned once (backward_rows).
  at::Tensor grad_coefs = at::empty_like(coefs), grad_sens = at::empty_like(sens), grad_x = at::empty_like(x);
  at::Tensor grad_disp_var = at::empty_like(var), grad_l1 = at::empty_like(l1);
  AT_DISPATCH_FLOATING_TYPES(coefs.scalar_type(), "window_variance_products_backward", [&] {
    using T = scalar_t;
    const Maps<T> maps = maps_of<T>(coefs, var, l1, mult);
    const ProductFields<T> products{sens.data_ptr<T>(),      x.data_ptr<T>(), y.data_ptr<T>(), grad_sens.data_ptr<T>(),
                                    grad_x.data_ptr<T>(),    sens.size(1),    maps.height,     maps.width};
    backward_rows<T>(maps, products, coefs.size(0), sens.size(1), grad_var.data_ptr<T>(), grad_coefs.data_ptr<T>(),
                     grad_l1.data_ptr<T>(), grad_disp_var.data_ptr<T>());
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
