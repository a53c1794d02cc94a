// Thin pybind11 layer over the agpt core. Per-call methods take numpy arrays of exactly the right
// dtype, shape and layout and refuse anything else: nothing is converted or copied silently.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "agpt/attention.hpp"
#include "agpt/gmm.hpp"
#include "agpt/mlp.hpp"
#include "agpt/model_io.hpp"
#include "agpt/tick.hpp"

#include <cmath>
#include <string>

#ifndef AGPT_MODULE_NAME
#define AGPT_MODULE_NAME _core
#endif

namespace py = pybind11;
using namespace agpt;

namespace {

template <typename T>
const char* dtype_label();
template <>
const char* dtype_label<double>() { return "float64"; }
template <>
const char* dtype_label<float>() { return "float32"; }

template <typename T>
void check_array(const py::array& a, const char* what) {
  if (!py::isinstance<py::array_t<T>>(a)) {
    throw py::type_error(std::string(what) + ": expected a numpy array of dtype " +
                         dtype_label<T>() + ", got dtype " +
                         py::str(a.dtype()).cast<std::string>() +
                         " (convert once outside the loop; nothing is converted silently)");
  }
  if (!(a.flags() & py::array::c_style)) {
    throw py::value_error(std::string(what) + ": the array must be C-contiguous");
  }
}

std::string shape_of(const py::array& a) {
  std::string s = "(";
  for (py::ssize_t i = 0; i < a.ndim(); ++i) s += (i ? ", " : "") + std::to_string(a.shape(i));
  return s + (a.ndim() == 1 ? ",)" : ")");
}

template <typename T>
void check_finite(const T* p, py::ssize_t n, const char* what) {
  for (py::ssize_t i = 0; i < n; ++i) {
    if (!std::isfinite(p[i])) {
      throw py::value_error(std::string(what) + ": element " + std::to_string(i) +
                            " is NaN or infinite");
    }
  }
}

// A 1-D input of length n: right dtype, contiguous, finite.
template <typename T>
const T* vec_in(const py::array& a, py::ssize_t n, const char* what) {
  check_array<T>(a, what);
  if (a.ndim() != 1 || a.shape(0) != n) {
    throw py::value_error(std::string(what) + ": expected shape (" + std::to_string(n) +
                          ",), got " + shape_of(a));
  }
  const T* p = static_cast<const T*>(a.data());
  check_finite(p, n, what);
  return p;
}

// A 2-D input [rows, n].
template <typename T>
const T* mat_in(const py::array& a, py::ssize_t n, const char* what) {
  check_array<T>(a, what);
  if (a.ndim() != 2 || a.shape(1) != n || a.shape(0) < 1) {
    throw py::value_error(std::string(what) + ": expected shape (rows, " + std::to_string(n) +
                          "), got " + shape_of(a));
  }
  const T* p = static_cast<const T*>(a.data());
  check_finite(p, a.shape(0) * n, what);
  return p;
}

template <typename T>
T* vec_out(py::array& a, py::ssize_t n, const char* what) {
  check_array<T>(a, what);
  if (a.ndim() != 1 || a.shape(0) < n) {
    throw py::value_error(std::string(what) + ": expected a 1-D buffer of at least " +
                          std::to_string(n) + " elements, got " + shape_of(a));
  }
  if (!a.writeable()) throw py::value_error(std::string(what) + ": the buffer is read-only");
  return static_cast<T*>(a.mutable_data());
}

// dict[str, ndarray] -> TensorDict (construction only).
TensorDict to_tensors(const std::map<std::string, py::array>& arrays) {
  TensorDict out;
  for (const auto& [name, a] : arrays) {
    Tensor t;
    if (py::isinstance<py::array_t<double>>(a)) t.dtype = DType::F64;
    else if (py::isinstance<py::array_t<float>>(a)) t.dtype = DType::F32;
    else if (py::isinstance<py::array_t<std::int64_t>>(a)) t.dtype = DType::I64;
    else if (py::isinstance<py::array_t<std::int32_t>>(a)) t.dtype = DType::I32;
    else if (py::isinstance<py::array_t<std::uint8_t>>(a)) t.dtype = DType::U8;
    else {
      throw ModelError("tensor '" + name + "': unsupported dtype " +
                       py::str(a.dtype()).cast<std::string>());
    }
    if (!(a.flags() & py::array::c_style)) {
      throw ModelError("tensor '" + name + "': the array must be C-contiguous");
    }
    for (py::ssize_t i = 0; i < a.ndim(); ++i) t.shape.push_back(a.shape(i));
    const auto* p = static_cast<const unsigned char*>(a.data());
    t.bytes.assign(p, p + a.nbytes());
    out.emplace(name, std::move(t));
  }
  return out;
}

std::map<std::string, py::array> to_numpy(const TensorDict& tensors) {
  std::map<std::string, py::array> d;
  for (const auto& [name, t] : tensors) {
    std::vector<py::ssize_t> shape(t.shape.begin(), t.shape.end());
    py::array a;
    switch (t.dtype) {
      case DType::F64: a = py::array_t<double>(shape); break;
      case DType::F32: a = py::array_t<float>(shape); break;
      case DType::I64: a = py::array_t<std::int64_t>(shape); break;
      case DType::I32: a = py::array_t<std::int32_t>(shape); break;
      case DType::U8: a = py::array_t<std::uint8_t>(shape); break;
    }
    std::copy(t.bytes.begin(), t.bytes.end(), static_cast<unsigned char*>(a.mutable_data()));
    d[name] = a;
  }
  return d;
}

bool cpu_supports_fast() {
#if defined(__x86_64__) || defined(_M_X64)
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") &&
         __builtin_cpu_supports("bmi2") && __builtin_cpu_supports("avx");
#else
  return true;
#endif
}

}  // namespace

PYBIND11_MODULE(AGPT_MODULE_NAME, m) {
  m.doc() =
      "agpt inference core (C++/Eigen). Per-call methods (log_likelihood, score, predict_into, "
      "step, forward, tick) are real-time: no allocation, inputs checked, never converted.";

  py::register_local_exception<ModelError>(m, "ModelError", PyExc_ValueError);
  py::register_local_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const InputError& e) {
      py::set_error(PyExc_ValueError, e.what());
    }
  });

  m.def("build_info", &build_info, "Variant, Eigen version, SIMD instruction sets in use.");
  m.def("cpu_supports_fast", &cpu_supports_fast,
        "True when this CPU runs the fast (x86-64-v3: AVX2 + FMA) variant.");
  m.attr("MODEL_FORMAT_VERSION") = kModelFormatVersion;

  py::class_<GmmScorer, std::shared_ptr<GmmScorer>>(
      m, "GmmScorer", py::module_local(), "Full-covariance Gaussian mixture log-likelihood of one sample (f64).")
      .def(py::init([](const py::array& weights, const py::array& means,
                       const py::array& precisions_cholesky) {
             check_array<double>(weights, "weights");
             check_array<double>(means, "means");
             check_array<double>(precisions_cholesky, "precisions_cholesky");
             if (weights.ndim() != 1 || means.ndim() != 2 || precisions_cholesky.ndim() != 3) {
               throw ModelError("GmmScorer: expected weights [K], means [K, d], "
                                "precisions_cholesky [K, d, d]");
             }
             const auto k = weights.shape(0);
             const auto d = means.shape(1);
             if (means.shape(0) != k || precisions_cholesky.shape(0) != k ||
                 precisions_cholesky.shape(1) != d || precisions_cholesky.shape(2) != d) {
               throw ModelError("GmmScorer: shapes " + shape_of(weights) + ", " + shape_of(means) +
                                ", " + shape_of(precisions_cholesky) +
                                " do not agree (expected [K], [K, d], [K, d, d])");
             }
             return std::make_shared<GmmScorer>(
                 static_cast<int>(k), static_cast<int>(d),
                 static_cast<const double*>(weights.data()),
                 static_cast<const double*>(means.data()),
                 static_cast<const double*>(precisions_cholesky.data()));
           }),
           py::arg("weights"), py::arg("means"), py::arg("precisions_cholesky"),
           "From scikit-learn's weights_, means_ and precisions_cholesky_ (full covariances).")
      .def_static(
          "from_covariances",
          [](const py::array& weights, const py::array& means, const py::array& covariances) {
            check_array<double>(weights, "weights");
            check_array<double>(means, "means");
            check_array<double>(covariances, "covariances");
            if (weights.ndim() != 1 || means.ndim() != 2 || covariances.ndim() != 3 ||
                means.shape(0) != weights.shape(0) || covariances.shape(0) != weights.shape(0) ||
                covariances.shape(1) != means.shape(1) || covariances.shape(2) != means.shape(1)) {
              throw ModelError("GmmScorer.from_covariances: expected weights [K], means [K, d], "
                               "covariances [K, d, d]");
            }
            return std::make_shared<GmmScorer>(GmmScorer::from_covariances(
                static_cast<int>(weights.shape(0)), static_cast<int>(means.shape(1)),
                static_cast<const double*>(weights.data()), static_cast<const double*>(means.data()),
                static_cast<const double*>(covariances.data())));
          },
          py::arg("weights"), py::arg("means"), py::arg("covariances"))
      .def(
          "log_likelihood",
          [](const GmmScorer& g, const py::array& x) {
            return g.log_likelihood(vec_in<double>(x, g.dim(), "x"));
          },
          py::arg("x"), "Real-time. log p(x) for x: float64 [d].")
      .def(
          "score_batch",
          [](const GmmScorer& g, const py::array& x) {
            const double* p = mat_in<double>(x, g.dim(), "x");
            py::array_t<double> out(x.shape(0));
            auto* o = out.mutable_data();
            for (py::ssize_t i = 0; i < x.shape(0); ++i) o[i] = g.log_likelihood(p + i * g.dim());
            return out;
          },
          py::arg("x"), "log p(x) for each row of x: float64 [n, d] (allocates; not per tick).")
      .def_property_readonly("n_components", &GmmScorer::n_components)
      .def_property_readonly("dim", &GmmScorer::dim);

  py::class_<StabilityScorer, std::shared_ptr<StabilityScorer>>(
      m, "StabilityScorer", py::module_local(),
      "Compress, standardise, optionally project, then GMM density or stable/unstable "
      "log-likelihood ratio (a weighted sum over members in an ensemble); higher = stabler.")
      .def_static(
          "from_arrays",
          [](const std::map<std::string, py::array>& tensors, const Metadata& meta) {
            return StabilityScorer::from_tensors(to_tensors(tensors), meta);
          },
          py::arg("tensors"), py::arg("metadata"))
      .def(
          "score",
          [](const StabilityScorer& s, const py::array& x) {
            return s.score(vec_in<double>(x, s.dim(), "x"));
          },
          py::arg("x"), "Real-time. Stability score of x: float64 [d].")
      .def(
          "score_batch",
          [](const StabilityScorer& s, const py::array& x) {
            const double* p = mat_in<double>(x, s.dim(), "x");
            py::array_t<double> out(x.shape(0));
            auto* o = out.mutable_data();
            for (py::ssize_t i = 0; i < x.shape(0); ++i) o[i] = s.score(p + i * s.dim());
            return out;
          },
          py::arg("x"), "Scores of each row of x: float64 [n, d] (allocates; not per tick).")
      .def_property_readonly("dim", &StabilityScorer::dim)
      .def_property_readonly("mixture_dim", &StabilityScorer::mixture_dim,
                             "The mixtures' dimension (the projection's rows, else dim).")
      .def_property_readonly("has_projection", &StabilityScorer::has_projection)
      .def_property_readonly("has_quantiles", &StabilityScorer::has_quantiles)
      .def_property_readonly("n_members", &StabilityScorer::n_members,
                             "Mixtures (or stable/unstable pairs) summed into the score.")
      .def_property_readonly("n_stages", &StabilityScorer::n_stages,
                             "Input stages (compression, standardisation, projection).")
      .def_property_readonly("bias", &StabilityScorer::bias,
                             "The constant added to the weighted sum of the members' scores.")
      .def_property_readonly("threshold", &StabilityScorer::threshold)
      .def_property_readonly("mode", [](const StabilityScorer& s) {
        return s.mode() == StabilityScorer::Mode::Ratio ? "ratio" : "density";
      });

  py::class_<Mlp, std::shared_ptr<Mlp>>(m, "Mlp", py::module_local(), "Dense network with input/output scaling (f32).")
      .def_static(
          "from_arrays",
          [](const std::map<std::string, py::array>& tensors, const Metadata& meta) {
            return Mlp::from_tensors(to_tensors(tensors), meta);
          },
          py::arg("tensors"), py::arg("metadata"))
      .def(
          "predict_into",
          [](const Mlp& net, const py::array& x, py::array out) {
            const float* xi = vec_in<float>(x, net.in_dim(), "x");
            net.predict(xi, vec_out<float>(out, net.out_dim(), "out"));
          },
          py::arg("x"), py::arg("out"), "Real-time. x: float32 [in_dim] -> out: float32 [out_dim].")
      .def(
          "predict",
          [](const Mlp& net, const py::array& x) {
            const float* xi = vec_in<float>(x, net.in_dim(), "x");
            py::array_t<float> out(net.out_dim());
            net.predict(xi, out.mutable_data());
            return out;
          },
          py::arg("x"), "x: float32 [in_dim] -> float32 [out_dim] (allocates the result).")
      .def_property_readonly("in_dim", &Mlp::in_dim)
      .def_property_readonly("out_dim", &Mlp::out_dim);

  py::class_<AttentionPolicy, std::shared_ptr<AttentionPolicy>>(
      m, "AttentionPolicy", py::module_local(),
      "Causal sliding-window self-attention policy: forward(window) or streaming step(x_t).")
      .def_static(
          "from_arrays",
          [](const std::map<std::string, py::array>& tensors, const Metadata& meta) {
            return AttentionPolicy::from_tensors(to_tensors(tensors), meta);
          },
          py::arg("tensors"), py::arg("metadata"))
      .def("reset", &AttentionPolicy::reset, "Forget the history; the next step is step 0.")
      .def(
          "step",
          [](AttentionPolicy& p, const py::array& x) {
            return p.step(vec_in<float>(x, p.config().d_in, "x"));
          },
          py::arg("x"), "Real-time. One time step x: float32 [d_in] -> output.")
      .def(
          "forward",
          [](const AttentionPolicy& p, const py::array& window) {
            const float* w = mat_in<float>(window, p.config().d_in, "window");
            return p.forward(w, static_cast<int>(window.shape(0)));
          },
          py::arg("window"), "Real-time. Output at the last row of window: float32 [T, d_in].")
      .def_property_readonly("d_in", [](const AttentionPolicy& p) { return p.config().d_in; })
      .def_property_readonly("d_model", [](const AttentionPolicy& p) { return p.config().d_model; })
      .def_property_readonly("n_heads", [](const AttentionPolicy& p) { return p.config().n_heads; })
      .def_property_readonly("n_blocks", [](const AttentionPolicy& p) { return p.config().n_blocks; })
      .def_property_readonly("d_ff", [](const AttentionPolicy& p) { return p.config().d_ff; })
      .def_property_readonly("window", [](const AttentionPolicy& p) { return p.config().window; })
      .def_property_readonly("alibi", [](const AttentionPolicy& p) { return p.config().alibi; })
      .def_property_readonly("receptive_field",
                             [](const AttentionPolicy& p) { return p.config().receptive_field(); })
      .def_property_readonly("steps", &AttentionPolicy::steps);

  py::class_<TickEngine, std::shared_ptr<TickEngine>>(
      m, "TickEngine", py::module_local(),
      "Stability score, policy step and initial grasp opening in one call per control tick.")
      .def(py::init([](std::shared_ptr<StabilityScorer> s, std::shared_ptr<AttentionPolicy> p,
                       std::shared_ptr<Mlp> g) {
             return std::make_shared<TickEngine>(std::move(s), std::move(p), std::move(g));
           }),
           py::arg("stability"), py::arg("policy"), py::arg("grasp"))
      .def(
          "tick",
          [](TickEngine& e, const py::array& stability_x, const py::array& policy_x,
             const py::array& grasp_x, py::array out) {
            const double* sx = vec_in<double>(stability_x, e.stability_dim(), "stability_x");
            const float* px = vec_in<float>(policy_x, e.policy_dim(), "policy_x");
            const float* gx = vec_in<float>(grasp_x, e.grasp_dim(), "grasp_x");
            e.tick(sx, px, gx, vec_out<double>(out, TickEngine::kOutSize, "out"));
          },
          py::arg("stability_x"), py::arg("policy_x"), py::arg("grasp_x"), py::arg("out"),
          "Real-time. out[0] = stability score, out[1] = score - threshold, out[2] = policy "
          "output, out[3] = initial grasp opening; stability_x float64 [stability_dim], "
          "policy_x float32 [policy_dim], grasp_x float32 [grasp_dim], out float64 [>= 4].")
      .def("reset", &TickEngine::reset, "Reset the policy's streaming history.")
      .def_property_readonly("stability_dim", &TickEngine::stability_dim)
      .def_property_readonly("policy_dim", &TickEngine::policy_dim)
      .def_property_readonly("grasp_dim", &TickEngine::grasp_dim)
      .def_property_readonly_static("OUT_SIZE", [](py::object) { return TickEngine::kOutSize; });

  m.def(
      "read_safetensors",
      [](const std::string& path) {
        ModelFile f = read_safetensors(path);
        return std::make_pair(to_numpy(f.tensors), f.metadata);
      },
      py::arg("path"), "Read a safetensors file with the core's own reader: (tensors, metadata).");
  m.def("load_stability", &load_stability, py::arg("path"),
        "Load and check a stability model file (agpt.kind = stability).");
  m.def("load_initial_grasp", &load_initial_grasp, py::arg("path"),
        "Load and check an initial grasp model file (agpt.kind = initial_grasp).");
  m.def("load_adaptation", &load_adaptation, py::arg("path"),
        "Load and check an adaptation policy file (agpt.kind = adaptation).");
}
