// Model files: safetensors with agpt metadata, read and validated in C++ so that a C++-only user
// (a ROS node, a lab's own loop) loads exactly what the Python side loads.
#pragma once

#include "agpt/attention.hpp"
#include "agpt/gmm.hpp"
#include "agpt/mlp.hpp"

#include <memory>
#include <string>

namespace agpt {

/// Version 2 added the optional tensors output.skip (initial grasp) and input.log1p_scale
/// (stability); a version-1 core would load such a file and silently ignore them, so files that
/// may hold them say 2. Version 3 added the stability tensors input.projection,
/// input.quantile_x and input.quantile_z (files without them still say 2). Version 4 added the
/// stability ensemble layout (stage{j}.input.*, member{i}.*, ensemble.*; single-mixture files
/// still say 2 or 3). This build reads 1 to 4.
constexpr int kModelFormatVersion = 4;
constexpr int kMinModelFormatVersion = 1;

struct ModelFile {
  std::string path;
  TensorDict tensors;
  Metadata metadata;
};

/// Reads a safetensors file; throws ModelError naming the file and what is wrong (truncated,
/// malformed header, offsets out of range, unsupported dtype, size mismatch).
ModelFile read_safetensors(const std::string& path);
/// Parses safetensors bytes already in memory (used by read_safetensors and the tests).
ModelFile parse_safetensors(const std::vector<unsigned char>& bytes, const std::string& name);

/// Checks agpt.kind and agpt.format_version (kMinModelFormatVersion..max_version; the default is
/// this build's; a smaller one stands in for an older core in the tests); throws ModelError naming
/// the file and field.
void check_kind(const ModelFile& f, const std::string& kind,
                int max_version = kModelFormatVersion);

std::shared_ptr<StabilityScorer> load_stability(const std::string& path);
std::shared_ptr<Mlp> load_initial_grasp(const std::string& path);
std::shared_ptr<AttentionPolicy> load_adaptation(const std::string& path);

}  // namespace agpt
