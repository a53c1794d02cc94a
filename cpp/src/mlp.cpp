#include "agpt/mlp.hpp"

#include <algorithm>
#include <sstream>

namespace agpt {

namespace {

std::vector<std::string> split_csv(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ',')) out.push_back(item);
  return out;
}

Eigen::VectorXf vec_f32(const TensorDict& t, const std::string& name, std::int64_t n) {
  const Tensor& x = require_tensor(t, name, DType::F32, {n});
  return Eigen::Map<const Eigen::VectorXf>(x.as<float>(), n);
}

}  // namespace

std::vector<DenseLayer> dense_layers_from_tensors(const TensorDict& t, const std::string& prefix,
                                                  const std::string& activations_csv,
                                                  std::int64_t expected_in) {
  const auto acts = split_csv(activations_csv);
  std::vector<DenseLayer> layers;
  std::int64_t in = expected_in;
  for (std::size_t i = 0;; ++i) {
    const std::string w_name = prefix + "." + std::to_string(i) + ".weight";
    if (!t.count(w_name)) break;
    const Tensor& w = require_tensor_rank(t, w_name, DType::F32, 2);
    if (w.shape[1] != in) {
      throw ModelError("tensor '" + w_name + "': expected " + std::to_string(in) +
                       " input columns, got shape " + shape_str(w.shape));
    }
    const std::int64_t out = w.shape[0];
    DenseLayer layer;
    layer.weight = Eigen::Map<const MatrixXfR>(w.as<float>(), out, in);
    layer.bias = vec_f32(t, prefix + "." + std::to_string(i) + ".bias", out);
    if (i >= acts.size()) {
      throw ModelError("layer '" + prefix + "." + std::to_string(i) +
                       "' has no activation: the activations list names " +
                       std::to_string(acts.size()) + " layers");
    }
    layer.activation = parse_activation(acts[i]);
    layers.push_back(std::move(layer));
    in = out;
  }
  if (layers.empty()) throw ModelError("missing tensor '" + prefix + ".0.weight'");
  if (layers.size() != acts.size()) {
    throw ModelError("the activations list names " + std::to_string(acts.size()) +
                     " layers, the file has " + std::to_string(layers.size()));
  }
  return layers;
}

Mlp::Mlp(std::vector<DenseLayer> layers, Eigen::VectorXf in_mean, Eigen::VectorXf in_scale,
         Eigen::VectorXf out_mean, Eigen::VectorXf out_scale)
    : layers_(std::move(layers)), in_mean_(std::move(in_mean)), out_mean_(std::move(out_mean)),
      out_scale_(std::move(out_scale)) {
  if (layers_.empty()) throw ModelError("MLP without layers");
  Eigen::Index widest = layers_.front().weight.cols();
  for (std::size_t i = 0; i < layers_.size(); ++i) {
    const auto& l = layers_[i];
    if (l.bias.size() != l.weight.rows()) {
      throw ModelError("MLP layer " + std::to_string(i) + ": bias has " +
                       std::to_string(l.bias.size()) + " entries, weight has " +
                       std::to_string(l.weight.rows()) + " rows");
    }
    if (i > 0 && l.weight.cols() != layers_[i - 1].weight.rows()) {
      throw ModelError("MLP layer " + std::to_string(i) + ": takes " +
                       std::to_string(l.weight.cols()) + " inputs, previous layer gives " +
                       std::to_string(layers_[i - 1].weight.rows()));
    }
    widest = std::max(widest, l.weight.rows());
  }
  if (in_mean_.size() != in_dim() || in_scale.size() != in_dim()) {
    throw ModelError("MLP: input.mean/input.scale must have " + std::to_string(in_dim()) +
                     " entries");
  }
  if (out_mean_.size() != out_dim() || out_scale_.size() != out_dim()) {
    throw ModelError("MLP: output.mean/output.scale must have " + std::to_string(out_dim()) +
                     " entries");
  }
  if (!(in_scale.array() > 0.0f).all()) throw ModelError("MLP: input.scale must be positive");
  in_inv_scale_ = in_scale.cwiseInverse();
  z_.resize(in_dim());
  buf_a_.resize(widest);
  buf_b_.resize(widest);
}

std::shared_ptr<Mlp> Mlp::from_tensors(const TensorDict& t, const Metadata& meta,
                                       const std::string& prefix) {
  const Tensor& mean = require_tensor_rank(t, "input.mean", DType::F32, 1);
  const std::int64_t d = mean.shape[0];
  auto layers = dense_layers_from_tensors(t, prefix, require_meta(meta, "agpt.mlp.activations"), d);
  const std::int64_t out = layers.back().weight.rows();
  auto mlp = std::make_shared<Mlp>(std::move(layers), vec_f32(t, "input.mean", d),
                                   vec_f32(t, "input.scale", d), vec_f32(t, "output.mean", out),
                                   vec_f32(t, "output.scale", out));
  if (t.count("output.skip")) {
    const Tensor& s = require_tensor(t, "output.skip", DType::F32, {out, d});
    mlp->set_skip(Eigen::Map<const MatrixXfR>(s.as<float>(), out, d));
  }
  return mlp;
}

void Mlp::set_skip(MatrixXfR skip) {
  if (skip.rows() != out_dim() || skip.cols() != in_dim()) {
    throw ModelError("MLP: output.skip must have shape [" + std::to_string(out_dim()) + ", " +
                     std::to_string(in_dim()) + "], got [" + std::to_string(skip.rows()) + ", " +
                     std::to_string(skip.cols()) + "]");
  }
  if (!skip.allFinite()) throw ModelError("MLP: output.skip holds NaN or infinity");
  skip_ = std::move(skip);
}

void Mlp::forward_raw(const float* x, float* y) const {
  const float* in = x;
  float* bufs[2] = {buf_a_.data(), buf_b_.data()};
  for (std::size_t i = 0; i < layers_.size(); ++i) {
    const auto& l = layers_[i];
    const bool last = i + 1 == layers_.size();
    float* out = last ? y : bufs[i % 2];
    Eigen::Map<Eigen::VectorXf> o(out, l.weight.rows());
    o.noalias() = l.weight * Eigen::Map<const Eigen::VectorXf>(in, l.weight.cols());
    o += l.bias;
    apply_activation(l.activation, out, l.weight.rows());
    in = out;
  }
}

void Mlp::predict(const float* x, float* y) const {
  z_ = (Eigen::Map<const Eigen::VectorXf>(x, in_dim()) - in_mean_).cwiseProduct(in_inv_scale_);
  forward_raw(z_.data(), y);
  Eigen::Map<Eigen::VectorXf> yv(y, out_dim());
  yv = yv.cwiseProduct(out_scale_) + out_mean_;
  if (skip_.size() != 0) yv.noalias() += skip_ * Eigen::Map<const Eigen::VectorXf>(x, in_dim());
}

}  // namespace agpt
