// Fused CPU kernel of the reflect-padded 3x3 window variance (mixdepth/core/window_variance.py):
//
//     var(i) = sum_o g_o(i)^2 V(j),   g_o(i) = m_o(i) sum_k c_k(i) F_k(j) + [o = 0] L(i),   j = reflect(i + o).
//
// Eager PyTorch needs about 45 full passes over K-channel maps for the forward and backward; this kernel does the
// same arithmetic one image row at a time, with every intermediate in a row buffer that stays in L1 cache. The
// backward runs in two passes so that each thread writes only its own rows: pass A (rows i) accumulates the
// gradients of c and L, pass B (rows j) gathers those of F and V from the up to four rows i whose window reads j,
// recomputing g_o instead of storing nine maps of it.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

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
  const scalar_t* coefs;   // (B, K, H, W)
  const scalar_t* fields;  // (B, K, H, W)
  const scalar_t* var;     // (B, 1, H, W)
  const scalar_t* l1;      // (B, 1, H, W)
  const scalar_t* mult;    // (9, H, W)
  int64_t channels, height, width;

  const scalar_t* coef_row(int64_t b, int64_t k, int64_t y) const {
    return coefs + ((b * channels + k) * height + y) * width;
  }
  const scalar_t* field_row(int64_t b, int64_t k, int64_t y) const {
    return fields + ((b * channels + k) * height + y) * width;
  }
  const scalar_t* var_row(int64_t b, int64_t y) const { return var + (b * height + y) * width; }
  const scalar_t* l1_row(int64_t b, int64_t y) const { return l1 + (b * height + y) * width; }
  const scalar_t* mult_row(int64_t offset, int64_t y) const { return mult + (offset * height + y) * width; }

  // g_o(y, x) for every x of row y, offset (dy, dx), into slope[0..W).
  void slope(int64_t b, int64_t y, int64_t dy, int64_t dx, scalar_t* slope) const {
    const int64_t source_row = reflect(y + dy, height);
    for (int64_t x = 0; x < width; ++x) slope[x] = 0;
    for (int64_t k = 0; k < channels; ++k) {
      const scalar_t* c = coef_row(b, k, y);
      const scalar_t* f = field_row(b, k, source_row);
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

template <typename scalar_t>
Maps<scalar_t> maps_of(const at::Tensor& coefs, const at::Tensor& fields, const at::Tensor& var,
                       const at::Tensor& l1, const at::Tensor& mult) {
  return Maps<scalar_t>{coefs.data_ptr<scalar_t>(), fields.data_ptr<scalar_t>(), var.data_ptr<scalar_t>(),
                        l1.data_ptr<scalar_t>(),    mult.data_ptr<scalar_t>(),   coefs.size(1),
                        coefs.size(2),              coefs.size(3)};
}

void check_inputs(const at::Tensor& coefs, const at::Tensor& fields, const at::Tensor& var, const at::Tensor& l1,
                  const at::Tensor& mult) {
  TORCH_CHECK(coefs.dim() == 4 && coefs.sizes() == fields.sizes(), "coefs and fields must be equal (B, K, H, W)");
  const int64_t batch = coefs.size(0), height = coefs.size(2), width = coefs.size(3);
  TORCH_CHECK(height >= 2 && width >= 2, "the reflect-padded window needs H, W >= 2");
  TORCH_CHECK(var.sizes() == at::IntArrayRef({batch, 1, height, width}), "disp_var must be (B, 1, H, W)");
  TORCH_CHECK(l1.sizes() == at::IntArrayRef({batch, 1, height, width}), "l1_term must be (B, 1, H, W)");
  TORCH_CHECK(mult.numel() == 9 * height * width, "multiplicity must be (9, 1, 1, H, W)");
  for (const at::Tensor* t : {&coefs, &fields, &var, &l1, &mult}) {
    TORCH_CHECK(t->device().is_cpu() && t->is_contiguous() && t->scalar_type() == coefs.scalar_type(),
                "inputs must be contiguous CPU tensors of one dtype");
  }
}

constexpr int64_t kGrainRows = 4;

at::Tensor forward(const at::Tensor& coefs, const at::Tensor& fields, const at::Tensor& var, const at::Tensor& l1,
                   const at::Tensor& mult) {
  check_inputs(coefs, fields, var, l1, mult);
  at::Tensor out = at::zeros_like(var);
  AT_DISPATCH_FLOATING_TYPES(coefs.scalar_type(), "window_variance_forward", [&] {
    const Maps<scalar_t> maps = maps_of<scalar_t>(coefs, fields, var, l1, mult);
    scalar_t* out_data = out.data_ptr<scalar_t>();
    const int64_t height = maps.height, width = maps.width;
    at::parallel_for(0, coefs.size(0) * height, kGrainRows, [&](int64_t begin, int64_t end) {
      std::vector<scalar_t> slope(width);
      for (int64_t row = begin; row < end; ++row) {
        const int64_t b = row / height, y = row % height;
        scalar_t* o = out_data + row * width;
        for (int64_t dy = -1; dy <= 1; ++dy) {
          const scalar_t* v = maps.var_row(b, reflect(y + dy, height));
          for (int64_t dx = -1; dx <= 1; ++dx) {
            maps.slope(b, y, dy, dx, slope.data());
            const scalar_t* g = slope.data();
            for_columns(width, dx, [&](int64_t x, int64_t xs) { o[x] += g[x] * g[x] * v[xs]; });
          }
        }
      }
    });
  });
  return out;
}

std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor> backward(const at::Tensor& grad_var_in,
                                                                    const at::Tensor& coefs, const at::Tensor& fields,
                                                                    const at::Tensor& var, const at::Tensor& l1,
                                                                    const at::Tensor& mult) {
  check_inputs(coefs, fields, var, l1, mult);
  const at::Tensor grad_var = grad_var_in.contiguous();
  TORCH_CHECK(grad_var.sizes() == var.sizes() && grad_var.scalar_type() == var.scalar_type(),
              "the gradient must match the output");
  at::Tensor grad_coefs = at::zeros_like(coefs);
  at::Tensor grad_fields = at::zeros_like(fields);
  at::Tensor grad_disp_var = at::zeros_like(var);
  at::Tensor grad_l1 = at::empty_like(l1);
  AT_DISPATCH_FLOATING_TYPES(coefs.scalar_type(), "window_variance_backward", [&] {
    const Maps<scalar_t> maps = maps_of<scalar_t>(coefs, fields, var, l1, mult);
    const scalar_t* upstream = grad_var.data_ptr<scalar_t>();
    scalar_t* g_coefs = grad_coefs.data_ptr<scalar_t>();
    scalar_t* g_fields = grad_fields.data_ptr<scalar_t>();
    scalar_t* g_var = grad_disp_var.data_ptr<scalar_t>();
    scalar_t* g_l1 = grad_l1.data_ptr<scalar_t>();
    const int64_t channels = maps.channels, height = maps.height, width = maps.width;
    const int64_t rows = coefs.size(0) * height;

    // Pass A, over the rows i of the window centres: d var(i) / d c(i) and d var(i) / d L(i).
    at::parallel_for(0, rows, kGrainRows, [&](int64_t begin, int64_t end) {
      std::vector<scalar_t> slope(width), scaled(width);
      for (int64_t row = begin; row < end; ++row) {
        const int64_t b = row / height, y = row % height;
        const scalar_t* up = upstream + row * width;
        for (int64_t dy = -1; dy <= 1; ++dy) {
          const int64_t source_row = reflect(y + dy, height);
          const scalar_t* v = maps.var_row(b, source_row);
          for (int64_t dx = -1; dx <= 1; ++dx) {
            maps.slope(b, y, dy, dx, slope.data());
            const scalar_t* m = maps.mult_row((dy + 1) * 3 + (dx + 1), y);
            scalar_t* s = scaled.data();
            const scalar_t* g = slope.data();
            // d var / d g_o = 2 up g_o V(j); the L1 term enters g_0 with weight one, the coefficients with m_o.
            for_columns(width, dx, [&](int64_t x, int64_t xs) { s[x] = 2 * up[x] * g[x] * v[xs]; });
            if (dy == 0 && dx == 0) {
              scalar_t* gl = g_l1 + row * width;
              for (int64_t x = 0; x < width; ++x) gl[x] = s[x];
            }
            for (int64_t x = 0; x < width; ++x) s[x] *= m[x];
            for (int64_t k = 0; k < channels; ++k) {
              scalar_t* gc = g_coefs + ((b * channels + k) * height + y) * width;
              const scalar_t* f = maps.field_row(b, k, source_row);
              for_columns(width, dx, [&](int64_t x, int64_t xs) { gc[x] += s[x] * f[xs]; });
            }
          }
        }
      }
    });

    // Pass B, over the rows j of the neighbours: gather d var(i) / d F(j) and d var(i) / d V(j) from every window
    // centre row i and offset dy with reflect(i + dy) = j (at most four (i, dy) pairs, more at the borders).
    at::parallel_for(0, rows, kGrainRows, [&](int64_t begin, int64_t end) {
      std::vector<scalar_t> slope(width), scaled(width);
      for (int64_t row = begin; row < end; ++row) {
        const int64_t b = row / height, j = row % height;
        const scalar_t* v = maps.var_row(b, j);
        scalar_t* gv = g_var + row * width;
        for (int64_t y = j - 1; y <= j + 1; ++y) {
          if (y < 0 || y >= height) continue;
          const scalar_t* up = upstream + (b * height + y) * width;
          for (int64_t dy = -1; dy <= 1; ++dy) {
            if (reflect(y + dy, height) != j) continue;
            for (int64_t dx = -1; dx <= 1; ++dx) {
              maps.slope(b, y, dy, dx, slope.data());
              const scalar_t* m = maps.mult_row((dy + 1) * 3 + (dx + 1), y);
              scalar_t* s = scaled.data();
              const scalar_t* g = slope.data();
              for_columns(width, dx, [&](int64_t x, int64_t xs) {
                gv[xs] += up[x] * g[x] * g[x];
                s[x] = 2 * up[x] * g[x] * v[xs] * m[x];
              });
              for (int64_t k = 0; k < channels; ++k) {
                scalar_t* gf = g_fields + ((b * channels + k) * height + j) * width;
                const scalar_t* c = maps.coef_row(b, k, y);
                for_columns(width, dx, [&](int64_t x, int64_t xs) { gf[xs] += s[x] * c[x]; });
              }
            }
          }
        }
      }
    });
  });
  return {grad_coefs, grad_fields, grad_disp_var, grad_l1};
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
}

TORCH_LIBRARY_IMPL(mixdepth_kernels, CPU, library) {
  library.impl("window_variance_forward", &forward);
  library.impl("window_variance_backward", &backward);
}
