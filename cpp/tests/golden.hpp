// Loads the golden files written by tools/make_golden.py.
#pragma once

#include "agpt/model_io.hpp"
#include "agpt/tick.hpp"

#include <fstream>
#include <iterator>
#include <memory>
#include <string>

inline agpt::ModelFile golden(const std::string& name) {
  return agpt::read_safetensors(std::string(AGPT_GOLDEN_DIR) + "/" + name);
}

/// The three golden models and a tick engine over them, as the golden and no-allocation tests
/// both use them. The files stay loaded: their golden.* tensors are the inputs and outputs.
struct GoldenEngine {
  agpt::ModelFile fs = golden("stability_ratio.safetensors");
  agpt::ModelFile fa = golden("adaptation.safetensors");
  agpt::ModelFile fg = golden("initial_grasp.safetensors");
  std::shared_ptr<agpt::StabilityScorer> scorer =
      agpt::StabilityScorer::from_tensors(fs.tensors, fs.metadata);
  std::shared_ptr<agpt::AttentionPolicy> policy =
      agpt::AttentionPolicy::from_tensors(fa.tensors, fa.metadata);
  std::shared_ptr<agpt::Mlp> grasp = agpt::Mlp::from_tensors(fg.tensors, fg.metadata);
  agpt::TickEngine engine{scorer, policy, grasp};
  const agpt::Tensor& x = fs.tensors.at("golden.x");      // stability inputs
  const agpt::Tensor& seq = fa.tensors.at("golden.seq");  // policy inputs
  const agpt::Tensor& gx = fg.tensors.at("golden.x");     // initial grasp inputs
};
