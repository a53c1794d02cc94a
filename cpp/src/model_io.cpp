#include "agpt/model_io.hpp"

namespace agpt {

void check_kind(const ModelFile& f, const std::string& kind, int max_version) {
  auto it = f.metadata.find("agpt.kind");
  if (it == f.metadata.end()) {
    throw ModelError(f.path + ": missing metadata field 'agpt.kind' (not an agpt model file?)");
  }
  if (it->second != kind) {
    throw ModelError(f.path + ": metadata field 'agpt.kind' is '" + it->second + "', expected '" +
                     kind + "'");
  }
  auto v = f.metadata.find("agpt.format_version");
  if (v == f.metadata.end()) throw ModelError(f.path + ": missing metadata field 'agpt.format_version'");
  bool known = false;
  for (int k = kMinModelFormatVersion; k <= max_version; ++k) {
    known = known || v->second == std::to_string(k);
  }
  if (!known) {
    throw ModelError(f.path + ": metadata field 'agpt.format_version' is '" + v->second +
                     "', this build reads versions " + std::to_string(kMinModelFormatVersion) +
                     " to " + std::to_string(max_version));
  }
}

namespace {
// Re-throws construction errors with the file name in front.
template <typename F>
auto with_path(const std::string& path, F&& make) {
  try {
    return make();
  } catch (const ModelError& e) {
    const std::string msg = e.what();
    if (msg.rfind(path, 0) == 0) throw;
    throw ModelError(path + ": " + msg);
  }
}
}  // namespace

std::shared_ptr<StabilityScorer> load_stability(const std::string& path) {
  return with_path(path, [&] {
    ModelFile f = read_safetensors(path);
    check_kind(f, "stability");
    return StabilityScorer::from_tensors(f.tensors, f.metadata);
  });
}

std::shared_ptr<Mlp> load_initial_grasp(const std::string& path) {
  return with_path(path, [&] {
    ModelFile f = read_safetensors(path);
    check_kind(f, "initial_grasp");
    return Mlp::from_tensors(f.tensors, f.metadata);
  });
}

std::shared_ptr<AttentionPolicy> load_adaptation(const std::string& path) {
  return with_path(path, [&] {
    ModelFile f = read_safetensors(path);
    check_kind(f, "adaptation");
    return AttentionPolicy::from_tensors(f.tensors, f.metadata);
  });
}

}  // namespace agpt
