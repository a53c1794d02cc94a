// Construction checks and file errors, without Python.
#include "golden.hpp"
#include "test_main.hpp"

#include <cstring>
#include <utility>

using namespace agpt;

namespace {
std::vector<unsigned char> file_bytes(const std::string& name) {
  ModelFile f = golden(name);  // make sure it parses first
  std::ifstream in(std::string(AGPT_GOLDEN_DIR) + "/" + name, std::ios::binary);
  return std::vector<unsigned char>((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}
}  // namespace

TEST(truncated_files_are_refused) {
  auto bytes = file_bytes("adaptation.safetensors");
  for (std::size_t keep : {std::size_t(0), std::size_t(7), std::size_t(8), std::size_t(60), bytes.size() / 2,
                           bytes.size() - 1}) {
    std::vector<unsigned char> cut(bytes.begin(), bytes.begin() + static_cast<std::ptrdiff_t>(keep));
    CHECK_THROWS(parse_safetensors(cut, "cut.safetensors"), ModelError, "cut.safetensors");
  }
}

TEST(wrong_kind_and_version) {
  ModelFile f = golden("adaptation.safetensors");
  CHECK_THROWS(check_kind(f, "stability"), ModelError, "expected 'stability'");
  f.metadata["agpt.format_version"] = "5";
  CHECK_THROWS(check_kind(f, "adaptation"), ModelError, "agpt.format_version");
  f.metadata["agpt.format_version"] = "1";  // files from before output.skip / input.log1p_scale
  check_kind(f, "adaptation");
  f.metadata["agpt.format_version"] = "2";
  check_kind(f, "adaptation");
  f.metadata["agpt.format_version"] = "3";  // files with a projection or quantile tables
  check_kind(f, "adaptation");
  f.metadata["agpt.format_version"] = "4";  // stability ensembles
  check_kind(f, "adaptation");
}

TEST(projected_stability_file_is_version_3_and_refused_by_an_older_reader) {
  ModelFile f = golden("stability_projected.safetensors");
  CHECK(f.metadata.at("agpt.format_version") == "3");
  check_kind(f, "stability");
  // A core that reads up to version 2 (the one before the projection) refuses the file.
  CHECK_THROWS(check_kind(f, "stability", 2), ModelError, "reads versions 1 to 2");
  // Stamped 2, the projection would be ignored by such a core: this one refuses it too.
  f.metadata["agpt.format_version"] = "2";
  CHECK_THROWS(StabilityScorer::from_tensors(f.tensors, f.metadata), ModelError,
               "needs agpt.format_version 3");
}

TEST(stability_ensemble_is_version_4_and_refused_by_an_older_reader) {
  ModelFile f = golden("stability_ensemble.safetensors");
  CHECK(f.metadata.at("agpt.format_version") == "4");
  check_kind(f, "stability");
  // A core that reads up to version 3 (the one before the ensemble layout) refuses the file.
  CHECK_THROWS(check_kind(f, "stability", 3), ModelError, "reads versions 1 to 3");
  // Stamped 3, such a core would not know the ensemble tensors: this one refuses it too.
  f.metadata["agpt.format_version"] = "3";
  CHECK_THROWS(StabilityScorer::from_tensors(f.tensors, f.metadata), ModelError,
               "needs agpt.format_version 4");
}

TEST(stability_ensemble_checks_name_the_tensor) {
  {
    ModelFile f = golden("stability_ensemble.safetensors");
    double* s = reinterpret_cast<double*>(f.tensors.at("ensemble.stage").bytes.data());
    s[1] = 2.0;  // there are two stages, 0 and 1
    CHECK_THROWS(StabilityScorer::from_tensors(f.tensors, f.metadata), ModelError,
                 "ensemble.stage");
  }
  {
    ModelFile f = golden("stability_ensemble.safetensors");
    double* w = reinterpret_cast<double*>(f.tensors.at("ensemble.weights").bytes.data());
    w[2] = 0.0;
    CHECK_THROWS(StabilityScorer::from_tensors(f.tensors, f.metadata), ModelError,
                 "must be positive");
  }
  {
    ModelFile f = golden("stability_ensemble.safetensors");
    f.tensors.erase("member1.unstable.means");
    CHECK_THROWS(StabilityScorer::from_tensors(f.tensors, f.metadata), ModelError,
                 "member1.unstable.means");
  }
  {
    ModelFile f = golden("stability_ensemble.safetensors");
    f.tensors.erase("ensemble.bias");
    CHECK_THROWS(StabilityScorer::from_tensors(f.tensors, f.metadata), ModelError,
                 "ensemble.bias");
  }
}

TEST(projected_stability_shape_and_knot_checks) {
  {
    ModelFile f = golden("stability_projected.safetensors");
    Tensor& pr = f.tensors.at("input.projection");
    pr.shape = {pr.shape[0] + 1, pr.shape[1]};
    pr.bytes.resize(pr.bytes.size() + static_cast<std::size_t>(pr.shape[1]) * 8, 0);
    CHECK_THROWS(StabilityScorer::from_tensors(f.tensors, f.metadata), ModelError,
                 "input.projection");
  }
  {
    ModelFile f = golden("stability_projected.safetensors");
    Tensor& qx = f.tensors.at("input.quantile_x");
    double* v = reinterpret_cast<double*>(qx.bytes.data());
    std::swap(v[0], v[qx.shape[1] - 1]);  // feature 0's knots out of order
    CHECK_THROWS(StabilityScorer::from_tensors(f.tensors, f.metadata), ModelError,
                 "not non-decreasing");
  }
  {
    ModelFile f = golden("stability_projected.safetensors");
    f.tensors.erase("input.quantile_z");
    CHECK_THROWS(StabilityScorer::from_tensors(f.tensors, f.metadata), ModelError,
                 "input.quantile_z");
  }
}

TEST(shape_errors_name_the_tensor) {
  ModelFile f = golden("adaptation.safetensors");
  Tensor& t = f.tensors.at("blocks.0.attn.out.weight");
  t.shape = {t.shape[0] / 2, t.shape[1] * 2};
  CHECK_THROWS(AttentionPolicy::from_tensors(f.tensors, f.metadata), ModelError,
               "blocks.0.attn.out.weight");
}

TEST(nan_weights_are_refused) {
  ModelFile f = golden("initial_grasp.safetensors");
  Tensor& t = f.tensors.at("layers.0.bias");
  float nan = std::nanf("");
  std::memcpy(t.bytes.data() + 4, &nan, 4);
  CHECK_THROWS(Mlp::from_tensors(f.tensors, f.metadata), ModelError, "layers.0.bias");
}

TEST(gmm_factor_checks) {
  const double w[1] = {1.0};
  const double mu[2] = {0.0, 0.0};
  const double lower[4] = {1.0, 0.0, 0.5, 1.0};
  CHECK_THROWS(GmmScorer(1, 2, w, mu, lower), ModelError, "not upper triangular");
  const double neg[4] = {-1.0, 0.0, 0.0, 1.0};
  CHECK_THROWS(GmmScorer(1, 2, w, mu, neg), ModelError, "non-positive diagonal");
  const double cov[4] = {2.0, 0.3, 0.3, 1.0};
  GmmScorer g = GmmScorer::from_covariances(1, 2, w, mu, cov);
  const double x[2] = {0.0, 0.0};
  // log N(0 | 0, C) = -log(2 pi) - 0.5 log det C
  CHECK_REL(g.log_likelihood(x), -std::log(2 * M_PI) - 0.5 * std::log(2.0 - 0.09), 1e-12);
}

TEST(build_info_reports_simd) {
  auto info = build_info();
  CHECK(info.count("simd") == 1);
#if defined(__x86_64__)
  CHECK(info["avx2"] == "1");  // the default build targets x86-64-v3
  CHECK(info["fma"] == "1");
#endif
}
