// The per-call path allocates nothing: Eigen's runtime guard (this binary's core is built with
// EIGEN_RUNTIME_NO_MALLOC, so any Eigen heap allocation while forbidden aborts) plus counters on
// operator new and, on glibc, malloc itself.
#include "agpt/tick.hpp"
#include "golden.hpp"
#include "test_main.hpp"

#include <atomic>
#include <cstdlib>
#include <new>

namespace {
std::atomic<long> g_news{0};
std::atomic<long> g_mallocs{0};
std::atomic<bool> g_counting{false};
}  // namespace

void* operator new(std::size_t n) {
  if (g_counting) ++g_news;
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }

#if defined(__GLIBC__)
extern "C" void* __libc_malloc(std::size_t);
extern "C" void* malloc(std::size_t n) {
  if (g_counting) ++g_mallocs;
  return __libc_malloc(n);
}
#endif

using namespace agpt;

namespace {
struct Guard {
  Guard() {
    g_news = 0;
    g_mallocs = 0;
    Eigen::internal::set_is_malloc_allowed(false);
    g_counting = true;
  }
  ~Guard() {
    g_counting = false;
    Eigen::internal::set_is_malloc_allowed(true);
  }
};
}  // namespace

TEST(core_is_built_with_the_malloc_guard) {
  CHECK(build_info()["eigen_runtime_no_malloc"] == "1");
}

TEST(per_call_methods_allocate_nothing) {
  GoldenEngine g;
  auto& scorer = g.scorer;
  auto& policy = g.policy;
  auto& grasp = g.grasp;
  const Tensor &x = g.x, &seq = g.seq, &gx = g.gx;
  TickEngine& engine = g.engine;
  double out[TickEngine::kOutSize];
  float y = 0.0f;
  double sink = 0.0;
  {
    Guard guard;
    for (int rep = 0; rep < 3; ++rep) {
      for (int t = 0; t < seq.shape[0]; ++t) {
        engine.tick(x.as<double>() + (t % x.shape[0]) * x.shape[1], seq.as<float>() + t * seq.shape[1],
                    gx.as<float>() + (t % gx.shape[0]) * gx.shape[1], out);
        sink += out[0] + out[2];
        sink += policy->forward(seq.as<float>(), t + 1);
        grasp->predict(gx.as<float>() + (t % gx.shape[0]) * gx.shape[1], &y);
        sink += y + scorer->score(x.as<double>());
      }
      engine.reset();
    }
  }
  CHECK(std::isfinite(sink));
  CHECK(g_news == 0);
  CHECK(g_mallocs == 0);
}

TEST(projected_scorer_allocates_nothing) {
  // The quantile map and the projection run in the scorer's own workspaces.
  ModelFile f = golden("stability_projected.safetensors");
  auto scorer = StabilityScorer::from_tensors(f.tensors, f.metadata);
  const Tensor& x = f.tensors.at("golden.x");
  double sink = 0.0;
  {
    Guard guard;
    for (int rep = 0; rep < 3; ++rep) {
      for (std::int64_t i = 0; i < x.shape[0]; ++i) sink += scorer->score(x.as<double>() + i * x.shape[1]);
    }
  }
  CHECK(std::isfinite(sink));
  CHECK(g_news == 0);
  CHECK(g_mallocs == 0);
}

TEST(ensemble_scorer_allocates_nothing) {
  // Format 4: every stage and member runs in workspaces made at load time.
  ModelFile f = golden("stability_ensemble.safetensors");
  auto scorer = StabilityScorer::from_tensors(f.tensors, f.metadata);
  const Tensor& x = f.tensors.at("golden.x");
  double sink = 0.0;
  {
    Guard guard;
    for (int rep = 0; rep < 3; ++rep) {
      for (std::int64_t i = 0; i < x.shape[0]; ++i) sink += scorer->score(x.as<double>() + i * x.shape[1]);
    }
  }
  CHECK(std::isfinite(sink));
  CHECK(g_news == 0);
  CHECK(g_mallocs == 0);
}

TEST(counters_do_see_allocations) {
  // The counters are live: an allocation inside the guard window is counted.
  Eigen::VectorXd* v = nullptr;
  {
    g_news = 0;
    g_mallocs = 0;
    g_counting = true;
    v = new Eigen::VectorXd(100);
    g_counting = false;
  }
  CHECK(g_news >= 1);
  CHECK(g_mallocs >= 1);
  delete v;
}
