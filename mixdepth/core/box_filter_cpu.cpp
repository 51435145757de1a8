// Fused CPU kernels of the reflect-padded 3x3 box mean and its adjoint (mixdepth/core/box_filter.py). The eager
// forms pad, slice and sum: five to eight passes over the (B, C, H, W) map; here each output row reads its three
// input rows once and writes once. The forward sums in the eager form's order ((a + b) + c down the rows, then along
// them, then / 9), so its values are bit-equal to it; the adjoint gathers what the forward scatters.
//
// 1-D, with r the reflection (r(-1) = 1, r(n) = n - 2): out[i] = x[r(i - 1)] + x[i] + x[r(i + 1)], so the adjoint is
//   u[j] = g[j - 1] + g[j] + g[j + 1]  (terms outside [0, n) dropped)  + g[0] if j == 1  + g[n - 1] if j == n - 2,
// and the 2-D filter is this along the rows and then along the columns.
#include <ATen/ATen.h>
#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <array>
#include <tuple>
#include <type_traits>
#include <vector>

namespace {

inline int64_t reflect(int64_t index, int64_t size) {
  return index < 0 ? -index : (index >= size ? 2 * size - 2 - index : index);
}

// The loops over one row, with restrict-qualified pointers so that they vectorise.
template <typename T>
void add_rows(int64_t n, const T* __restrict__ a, const T* __restrict__ b, const T* __restrict__ c,
              T* __restrict__ out) {
  for (int64_t x = 0; x < n; ++x) out[x] = (a[x] + b[x]) + c[x];
}

template <typename T>
void add_row(int64_t n, const T* __restrict__ a, T* __restrict__ out) {
  for (int64_t x = 0; x < n; ++x) out[x] += a[x];
}

// out[x] = (t[x - 1] + t[x] + t[x + 1]) / 9 for the interior columns.
template <typename T>
void window_row(int64_t width, const T* __restrict__ t, T* __restrict__ out) {
  for (int64_t x = 1; x < width - 1; ++x) out[x] = ((t[x - 1] + t[x]) + t[x + 1]) / T(9);
}

// The three window moments' row sums, the products formed on the fly instead of stacked maps (eager: cat x, x^2, x y).
template <typename T>
void add_square_rows(int64_t n, const T* __restrict__ a, const T* __restrict__ b, const T* __restrict__ c,
                     T* __restrict__ out) {
  for (int64_t x = 0; x < n; ++x) out[x] = (a[x] * a[x] + b[x] * b[x]) + c[x] * c[x];
}

template <typename T>
void add_product_rows(int64_t n, const T* __restrict__ a, const T* __restrict__ a_other, const T* __restrict__ b,
                      const T* __restrict__ b_other, const T* __restrict__ c, const T* __restrict__ c_other,
                      T* __restrict__ out) {
  for (int64_t x = 0; x < n; ++x) out[x] = (a[x] * a_other[x] + b[x] * b_other[x]) + c[x] * c_other[x];
}

// out = a + 2 x b + y c: the gradient of x from those of its window means of x, x^2 and x y.
template <typename T>
void combine_moment_gradients(int64_t n, const T* __restrict__ a, const T* __restrict__ b, const T* __restrict__ c,
                              const T* __restrict__ x, const T* __restrict__ y, T* __restrict__ out) {
  for (int64_t i = 0; i < n; ++i) out[i] = a[i] + 2 * x[i] * b[i] + y[i] * c[i];
}

// The 3-tap window along a row of column sums t, reflected at both ends, into row.
template <typename T>
void window_columns(int64_t width, const T* t, T* row) {
  window_row<T>(width, t, row);
  row[0] = ((t[1] + t[0]) + t[1]) / T(9);
  row[width - 1] = ((t[width - 2] + t[width - 1]) + t[width - 2]) / T(9);
}

void check_input(const at::Tensor& x, const char* name) {
  TORCH_CHECK(x.dim() == 4 && x.size(2) >= 2 && x.size(3) >= 2, name, " must be (B, C, H, W) with H, W >= 2");
  TORCH_CHECK(x.device().is_cpu() && x.is_contiguous(), name, " must be a contiguous CPU tensor");
}

// Calls body(plane, y, row buffer) for every row y < height of planes planes, in parallel, each thread with its own
// buffer of buffer_rows rows of width columns.
template <typename T, typename Body>
void for_rows(int64_t planes, int64_t height, int64_t width, Body body, int64_t buffer_rows = 1) {
  at::parallel_for(0, planes * height, 16, [&](int64_t begin, int64_t end) {
    std::vector<T> buffer(buffer_rows * width);
    for (int64_t task = begin; task < end; ++task) body(task / height, task % height, buffer.data());
  });
}

// The (B x C) planes of a (B, C, H, W) tensor.
inline int64_t planes_of(const at::Tensor& x) { return x.size(0) * x.size(1); }

// out = filter applied plane by plane: filter(plane's input, height, width, y, row buffer, output row) for every
// row y of every (B x C) plane of the (B, C, H, W) tensor x.
template <typename Filter>
at::Tensor filter_planes(const at::Tensor& x, const char* name, Filter filter) {
  check_input(x, name);
  at::Tensor out = at::empty_like(x);
  const int64_t height = x.size(2), width = x.size(3), plane_size = height * width;
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "filter_planes", [&] {
    using T = scalar_t;
    const T* in = x.data_ptr<T>();
    T* result = out.data_ptr<T>();
    for_rows<T>(planes_of(x), height, width, [&](int64_t plane, int64_t y, T* t) {
      filter(in + plane * plane_size, height, width, y, t, result + plane * plane_size + y * width);
    });
  });
  return out;
}

at::Tensor box_mean3(const at::Tensor& x) {
  return filter_planes(x, "x", [](const auto* base, int64_t height, int64_t width, int64_t y, auto* t, auto* row) {
    using T = std::remove_const_t<std::remove_pointer_t<decltype(base)>>;
    add_rows<T>(width, base + reflect(y - 1, height) * width, base + y * width, base + reflect(y + 1, height) * width,
                t);
    window_columns<T>(width, t, row);
  });
}

// The window means of x, x^2 and x y (the prediction's SSIM statistics), each (B, C, H, W): box_mean3 of the stacked
// products without stacking them.
std::tuple<at::Tensor, at::Tensor, at::Tensor> window_moments(const at::Tensor& x, const at::Tensor& y_in) {
  check_input(x, "x");
  check_input(y_in, "y");
  TORCH_CHECK(x.sizes() == y_in.sizes() && x.scalar_type() == y_in.scalar_type(), "x and y must match");
  std::array<at::Tensor, 3> out = {at::empty_like(x), at::empty_like(x), at::empty_like(x)};
  const int64_t planes = planes_of(x), height = x.size(2), width = x.size(3), plane_size = height * width;
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "window_moments", [&] {
    using T = scalar_t;
    const T *px = x.data_ptr<T>(), *py = y_in.data_ptr<T>();
    std::array<T*, 3> results = {out[0].data_ptr<T>(), out[1].data_ptr<T>(), out[2].data_ptr<T>()};
    // The three moments as 3 x planes planes: kind k of plane p is plane k * planes + p.
    for_rows<T>(3 * planes, height, width, [&](int64_t kind_plane, int64_t y, T* t) {
      const int64_t kind = kind_plane / planes, plane = kind_plane % planes;
      const int64_t r0 = plane * plane_size + reflect(y - 1, height) * width, r1 = plane * plane_size + y * width;
      const int64_t r2 = plane * plane_size + reflect(y + 1, height) * width;
      if (kind == 0) {
        add_rows<T>(width, px + r0, px + r1, px + r2, t);
      } else if (kind == 1) {
        add_square_rows<T>(width, px + r0, px + r1, px + r2, t);
      } else {
        add_product_rows<T>(width, px + r0, py + r0, px + r1, py + r1, px + r2, py + r2, t);
      }
      window_columns<T>(width, t, results[kind] + r1);
    });
  });
  return {out[0], out[1], out[2]};
}

// One row y of the adjoint of a plane (height x width) of base: the 1-D adjoint above down the rows, into the column
// sums t, then along the row into row.
template <typename T>
void adjoint_row(const T* base, int64_t height, int64_t width, int64_t y, T* t, T* row) {
  std::copy(base + y * width, base + (y + 1) * width, t);
  if (y >= 1) add_row<T>(width, base + (y - 1) * width, t);
  if (y + 1 < height) add_row<T>(width, base + (y + 1) * width, t);
  if (y == 1) add_row<T>(width, base, t);
  if (y == height - 2) add_row<T>(width, base + (height - 1) * width, t);
  window_row<T>(width, t, row);
  row[0] = (t[0] + t[1]) / T(9);
  row[width - 1] = (t[width - 2] + t[width - 1]) / T(9);
  row[1] += t[0] / T(9);
  row[width - 2] += t[width - 1] / T(9);
}

at::Tensor box_mean3_adjoint(const at::Tensor& grad) {
  return filter_planes(grad, "grad", [](const auto* base, int64_t height, int64_t width, int64_t y, auto* t,
                                        auto* row) { adjoint_row(base, height, width, y, t, row); });
}

// The gradient of x through window_moments: from those of (mx, mxx, mxy), stacked (B, 3C, H, W) by kind, the
// adjoint box mean of each, combined as A(g_mx) + 2 x A(g_mxx) + y A(g_mxy) without writing the three adjoints.
at::Tensor window_moments_adjoint(const at::Tensor& grad_stats, const at::Tensor& x, const at::Tensor& y_in) {
  check_input(grad_stats, "grad_stats");
  check_input(x, "x");
  check_input(y_in, "y");
  TORCH_CHECK(x.sizes() == y_in.sizes() && x.scalar_type() == y_in.scalar_type(), "x and y must match");
  const int64_t batch = x.size(0), colours = x.size(1), height = x.size(2), width = x.size(3);
  TORCH_CHECK(grad_stats.sizes() == at::IntArrayRef({batch, 3 * colours, height, width}) &&
                  grad_stats.scalar_type() == x.scalar_type(),
              "grad_stats must be (B, 3C, H, W) with x (B, C, H, W)");
  at::Tensor out = at::empty_like(x);
  const int64_t plane_size = height * width;
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "window_moments_adjoint", [&] {
    using T = scalar_t;
    const T *g = grad_stats.data_ptr<T>(), *px = x.data_ptr<T>(), *py = y_in.data_ptr<T>();
    T* result = out.data_ptr<T>();
    // Per thread: the column sums (one row) and the three adjoint rows.
    for_rows<T>(batch * colours, height, width, [&](int64_t plane, int64_t row, T* buffer) {
      const int64_t b = plane / colours, c = plane % colours;
      T *t = buffer, *a = buffer + width;
      for (int64_t kind = 0; kind < 3; ++kind) {
        const T* base = g + (b * 3 * colours + kind * colours + c) * plane_size;
        adjoint_row<T>(base, height, width, row, t, a + kind * width);
      }
      const int64_t at = plane * plane_size + row * width;
      combine_moment_gradients<T>(width, a, a + width, a + 2 * width, px + at, py + at, result + at);
    }, 4);
  });
  return out;
}

}  // namespace

TORCH_LIBRARY_FRAGMENT(mixdepth_kernels, library) {
  library.def("box_mean3(Tensor x) -> Tensor");
  library.def("box_mean3_adjoint(Tensor grad) -> Tensor");
  library.def("window_moments(Tensor x, Tensor y) -> (Tensor, Tensor, Tensor)");
  library.def("window_moments_adjoint(Tensor grad_stats, Tensor x, Tensor y) -> Tensor");
}

TORCH_LIBRARY_IMPL(mixdepth_kernels, CPU, library) {
  library.impl("box_mean3", &box_mean3);
  library.impl("box_mean3_adjoint", &box_mean3_adjoint);
  library.impl("window_moments", &window_moments);
  library.impl("window_moments_adjoint", &window_moments_adjoint);
}
