// Dense feed-forward network, f32: the initial grasp generator and the attention policy's head.
#pragma once

#include "agpt/common.hpp"

#include <memory>
#include <vector>

namespace agpt {

/// One dense layer y = act(W x + b), W [out, in] row-major as torch.nn.Linear stores it.
struct DenseLayer {
  MatrixXfR weight;
  Eigen::VectorXf bias;
  Activation activation = Activation::Identity;
};

/// Stack of dense layers with input standardisation and output de-standardisation:
/// y = out_mean + out_scale * net((x - in_mean) / in_scale) [+ skip x].
/// The optional linear skip (tensor output.skip [out, in], raw units) lets the initial grasp
/// predict the squeeze past the contact opening: a = theta + net(...).
/// Not thread-safe (own workspace). Real-time: predict() allocates nothing.
class Mlp {
 public:
  Mlp(std::vector<DenseLayer> layers, Eigen::VectorXf in_mean, Eigen::VectorXf in_scale,
      Eigen::VectorXf out_mean, Eigen::VectorXf out_scale);

  /// From tensors layers.{i}.weight / layers.{i}.bias (i = 0..n-1, consecutive), input.mean,
  /// input.scale, output.mean, output.scale, optional output.skip [out, in], and metadata
  /// agpt.mlp.activations ("relu,relu,identity").
  static std::shared_ptr<Mlp> from_tensors(const TensorDict& t, const Metadata& meta,
                                           const std::string& prefix = "layers");

  /// Adds y += skip x after the de-standardisation; skip is [out_dim(), in_dim()], finite.
  void set_skip(MatrixXfR skip);
  bool has_skip() const { return skip_.size() != 0; }

  /// Real-time. x[in_dim()] -> y[out_dim()]; x must be finite (not checked here).
  void predict(const float* x, float* y) const;

  /// Real-time. The raw network without the input/output affine maps (used as the policy head).
  void forward_raw(const float* x, float* y) const;

  int in_dim() const { return static_cast<int>(layers_.front().weight.cols()); }
  int out_dim() const { return static_cast<int>(layers_.back().weight.rows()); }
  const std::vector<DenseLayer>& layers() const { return layers_; }

 private:
  std::vector<DenseLayer> layers_;
  Eigen::VectorXf in_mean_, in_inv_scale_, out_mean_, out_scale_;
  MatrixXfR skip_;  // empty = no skip
  mutable Eigen::VectorXf z_, buf_a_, buf_b_;  // workspaces sized to the widest layer
};

/// Parses "layers.{i}.weight/bias" into dense layers; activations from a comma list.
std::vector<DenseLayer> dense_layers_from_tensors(const TensorDict& t, const std::string& prefix,
                                                  const std::string& activations_csv,
                                                  std::int64_t expected_in);

}  // namespace agpt
