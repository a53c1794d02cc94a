// The core reproduces what scikit-learn and PyTorch computed (golden vectors written by Python).
#include "golden.hpp"
#include "test_main.hpp"

#include <algorithm>
#include <cmath>

using namespace agpt;

TEST(gmm_ratio_matches_sklearn_golden) {
  ModelFile f = golden("stability_ratio.safetensors");
  check_kind(f, "stability");
  auto scorer = StabilityScorer::from_tensors(f.tensors, f.metadata);
  const Tensor& x = f.tensors.at("golden.x");
  const Tensor& score = f.tensors.at("golden.score");
  const auto n = x.shape[0], d = x.shape[1];
  CHECK(scorer->dim() == d);
  CHECK(scorer->mode() == StabilityScorer::Mode::Ratio);
  CHECK(scorer->threshold() == 0.25);
  for (std::int64_t i = 0; i < n; ++i) {
    CHECK_REL(scorer->score(x.as<double>() + i * d), score.as<double>()[i], 1e-9);
  }
}

TEST(gmm_density_matches_sklearn_golden) {
  ModelFile f = golden("stability_ratio.safetensors");
  const Tensor& w = f.tensors.at("stable.weights");
  const Tensor& mu = f.tensors.at("stable.means");
  const Tensor& u = f.tensors.at("stable.precisions_cholesky");
  GmmScorer g(static_cast<int>(w.shape[0]), static_cast<int>(mu.shape[1]), w.as<double>(),
              mu.as<double>(), u.as<double>());
  const Tensor& x = f.tensors.at("golden.x");
  const Tensor& mean = f.tensors.at("input.mean");
  const Tensor& scale = f.tensors.at("input.scale");
  const Tensor& ll = f.tensors.at("golden.stable_ll");
  const Tensor& c = f.tensors.at("input.log1p_scale");  // the golden file compresses 3 features
  const auto d = x.shape[1];
  std::vector<double> z(static_cast<std::size_t>(d));
  for (std::int64_t i = 0; i < x.shape[0]; ++i) {
    for (std::int64_t j = 0; j < d; ++j) {
      double v = x.as<double>()[i * d + j];
      const double cj = c.as<double>()[j];
      if (cj > 0.0) v = std::log1p(std::max(v, 0.0) / cj);
      z[j] = (v - mean.as<double>()[j]) / scale.as<double>()[j];
    }
    CHECK_REL(g.log_likelihood(z.data()), ll.as<double>()[i], 1e-9);
  }
}

TEST(projected_gmm_ratio_matches_python_golden) {
  // log1p, quantile knots (ties, both ends), standardisation, projection 10 -> 4, ratio.
  ModelFile f = golden("stability_projected.safetensors");
  check_kind(f, "stability");
  auto scorer = StabilityScorer::from_tensors(f.tensors, f.metadata);
  const Tensor& x = f.tensors.at("golden.x");
  const Tensor& score = f.tensors.at("golden.score");
  CHECK(scorer->dim() == x.shape[1]);
  CHECK(scorer->mixture_dim() == f.tensors.at("golden.u").shape[1]);
  CHECK(scorer->has_projection() && scorer->has_quantiles());
  CHECK(scorer->mode() == StabilityScorer::Mode::Ratio);
  for (std::int64_t i = 0; i < x.shape[0]; ++i) {
    CHECK_REL(scorer->score(x.as<double>() + i * x.shape[1]), score.as<double>()[i], 1e-9);
  }
}

TEST(stability_ensemble_matches_python_golden) {
  // Format 4: three ratio members on two input stages, weights and a bias.
  ModelFile f = golden("stability_ensemble.safetensors");
  check_kind(f, "stability");
  auto scorer = StabilityScorer::from_tensors(f.tensors, f.metadata);
  const Tensor& x = f.tensors.at("golden.x");
  const Tensor& score = f.tensors.at("golden.score");
  CHECK(scorer->n_members() == 3 && scorer->n_stages() == 2);
  CHECK(scorer->bias() == -0.4 && scorer->threshold() == 0.1);
  CHECK(scorer->mode() == StabilityScorer::Mode::Ratio);
  for (std::int64_t i = 0; i < x.shape[0]; ++i) {
    CHECK_REL(scorer->score(x.as<double>() + i * x.shape[1]), score.as<double>()[i], 1e-9);
  }
}

TEST(mlp_matches_torch_golden) {
  ModelFile f = golden("initial_grasp.safetensors");
  check_kind(f, "initial_grasp");
  auto net = Mlp::from_tensors(f.tensors, f.metadata);
  const Tensor& x = f.tensors.at("golden.x");
  const Tensor& y = f.tensors.at("golden.y");
  CHECK(net->in_dim() == x.shape[1]);
  CHECK(net->has_skip());  // the golden network carries the opening skip (output.skip)
  for (std::int64_t i = 0; i < x.shape[0]; ++i) {
    float out = 0.0f;
    net->predict(x.as<float>() + i * x.shape[1], &out);
    CHECK_REL(out, y.as<float>()[i], 1e-5);
  }
}

TEST(attention_stream_and_window_match_torch_golden) {
  ModelFile f = golden("adaptation.safetensors");
  check_kind(f, "adaptation");
  auto policy = AttentionPolicy::from_tensors(f.tensors, f.metadata);
  const Tensor& seq = f.tensors.at("golden.seq");
  const Tensor& stream = f.tensors.at("golden.stream");
  const int d = static_cast<int>(seq.shape[1]);
  const int r = policy->config().receptive_field();
  policy->reset();
  for (int t = 0; t < seq.shape[0]; ++t) {
    const float* xt = seq.as<float>() + static_cast<std::ptrdiff_t>(t) * d;
    const float streamed = policy->step(xt);
    CHECK_REL(streamed, stream.as<float>()[t], 1e-5);
    const int rows = std::min(t + 1, r + 3);
    const float windowed = policy->forward(xt - static_cast<std::ptrdiff_t>(rows - 1) * d, rows);
    CHECK_REL(windowed, stream.as<float>()[t], 1e-5);
  }
}

TEST(tick_engine_combines_both) {
  GoldenEngine g;
  const auto &fs = g.fs, &fa = g.fa, &fg = g.fg;
  const Tensor &x = g.x, &seq = g.seq, &gx = g.gx;
  TickEngine& engine = g.engine;
  double out[TickEngine::kOutSize];
  for (int t = 0; t < 10; ++t) {
    engine.tick(x.as<double>() + t * x.shape[1], seq.as<float>() + t * seq.shape[1],
                gx.as<float>() + t * gx.shape[1], out);
    CHECK_REL(out[3], fg.tensors.at("golden.y").as<float>()[t], 1e-5);
    CHECK_REL(out[0], fs.tensors.at("golden.score").as<double>()[t], 1e-9);
    CHECK_REL(out[1], out[0] - 0.25, 1e-12);
    CHECK_REL(out[2], fa.tensors.at("golden.stream").as<float>()[t], 1e-5);
  }
}
