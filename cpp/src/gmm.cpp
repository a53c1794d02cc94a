#include "agpt/gmm.hpp"

#include <Eigen/Cholesky>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace agpt {

namespace {
constexpr double kLog2Pi = 1.8378770664093454835606594728112;
}

GmmScorer::GmmScorer(int n_components, int dim, const double* weights, const double* means,
                     const double* precisions_cholesky)
    : k_(n_components), d_(dim) {
  if (k_ < 1 || d_ < 1) {
    throw ModelError("GMM needs at least one component and one dimension, got K=" +
                     std::to_string(k_) + ", d=" + std::to_string(d_));
  }
  w_t_.resize(static_cast<Eigen::Index>(k_) * d_, d_);
  offset_.resize(static_cast<Eigen::Index>(k_) * d_);
  log_norm_.resize(k_);
  y_.resize(static_cast<Eigen::Index>(k_) * d_);
  lp_.resize(k_);

  double weight_sum = 0.0;
  for (int k = 0; k < k_; ++k) {
    if (!(weights[k] > 0.0) || !std::isfinite(weights[k])) {
      throw ModelError("GMM weights[" + std::to_string(k) + "] = " + std::to_string(weights[k]) +
                       ": mixture weights must be positive and finite");
    }
    weight_sum += weights[k];
  }
  if (std::abs(weight_sum - 1.0) > 1e-6) {
    throw ModelError("GMM weights sum to " + std::to_string(weight_sum) + ", expected 1");
  }

  for (int k = 0; k < k_; ++k) {
    Eigen::Map<const MatrixXdR> u(precisions_cholesky + static_cast<std::ptrdiff_t>(k) * d_ * d_,
                                  d_, d_);
    Eigen::Map<const Eigen::VectorXd> mu(means + static_cast<std::ptrdiff_t>(k) * d_, d_);
    if (!u.allFinite() || !mu.allFinite()) {
      throw ModelError("GMM component " + std::to_string(k) + ": NaN or infinity in the " +
                       (mu.allFinite() ? "precision Cholesky factor" : "mean"));
    }
    // The log-determinant shortcut (sum of log diagonal) needs a triangular factor.
    const double scale = u.cwiseAbs().maxCoeff();
    for (int i = 1; i < d_; ++i) {
      for (int j = 0; j < i; ++j) {
        if (std::abs(u(i, j)) > 1e-12 * scale) {
          throw ModelError("GMM component " + std::to_string(k) +
                           ": precision Cholesky factor is not upper triangular (element [" +
                           std::to_string(i) + ", " + std::to_string(j) + "] is non-zero)");
        }
      }
    }
    double log_det = 0.0;
    for (int i = 0; i < d_; ++i) {
      if (!(u(i, i) > 0.0)) {
        throw ModelError("GMM component " + std::to_string(k) +
                         ": precision Cholesky factor has a non-positive diagonal element " +
                         std::to_string(i));
      }
      log_det += std::log(u(i, i));
    }
    // Row k*d + j of w_t_ is column j of U_k, so (w_t_ x)[k*d + j] = (x^T U_k)_j.
    w_t_.middleRows(static_cast<Eigen::Index>(k) * d_, d_) = u.transpose();
    offset_.segment(static_cast<Eigen::Index>(k) * d_, d_) = u.transpose() * mu;
    log_norm_[k] = std::log(weights[k]) + log_det - 0.5 * d_ * kLog2Pi;
  }
}

GmmScorer GmmScorer::from_covariances(int n_components, int dim, const double* weights,
                                      const double* means, const double* covariances) {
  if (n_components < 1 || dim < 1) {
    throw ModelError("GMM needs at least one component and one dimension");
  }
  MatrixXdR factors(static_cast<Eigen::Index>(n_components) * dim, dim);
  for (int k = 0; k < n_components; ++k) {
    Eigen::Map<const MatrixXdR> cov(covariances + static_cast<std::ptrdiff_t>(k) * dim * dim, dim,
                                    dim);
    if (!cov.allFinite()) {
      throw ModelError("GMM component " + std::to_string(k) + ": NaN or infinity in covariance");
    }
    Eigen::LLT<Eigen::MatrixXd> llt(cov);
    if (llt.info() != Eigen::Success) {
      throw ModelError("GMM component " + std::to_string(k) +
                       ": covariance is not positive definite");
    }
    // As scikit-learn: cov = L L^T, precision Cholesky U = (L^{-1})^T (upper triangular).
    Eigen::MatrixXd l_inv = llt.matrixL().solve(Eigen::MatrixXd::Identity(dim, dim));
    factors.middleRows(static_cast<Eigen::Index>(k) * dim, dim) = l_inv.transpose();
  }
  return GmmScorer(n_components, dim, weights, means, factors.data());
}

double GmmScorer::log_likelihood(const double* x) const {
  Eigen::Map<const Eigen::VectorXd> xv(x, d_);
  y_.noalias() = w_t_ * xv;
  y_ -= offset_;
  double max_lp = -std::numeric_limits<double>::infinity();
  for (int k = 0; k < k_; ++k) {
    const double sq = y_.segment(static_cast<Eigen::Index>(k) * d_, d_).squaredNorm();
    lp_[k] = log_norm_[k] - 0.5 * sq;
    if (lp_[k] > max_lp) max_lp = lp_[k];
  }
  double acc = 0.0;
  for (int k = 0; k < k_; ++k) acc += std::exp(lp_[k] - max_lp);
  return max_lp + std::log(acc);
}

InputStage::InputStage(Eigen::VectorXd mean, Eigen::VectorXd scale, MatrixXdR projection)
    : mean_(std::move(mean)), proj_(std::move(projection)) {
  const auto d = mean_.size();
  if (d < 1) throw ModelError("stability scorer: input.mean is empty");
  if (scale.size() != d) {
    throw ModelError("stability scorer: input.mean/input.scale have " + std::to_string(d) + "/" +
                     std::to_string(scale.size()) + " entries");
  }
  if (has_projection() && proj_.cols() != d) {
    throw ModelError("stability scorer: input.projection has " + std::to_string(proj_.cols()) +
                     " columns, input.mean " + std::to_string(d) + " entries");
  }
  if (has_projection() && !proj_.allFinite()) {
    throw ModelError("stability scorer: input.projection holds NaN or infinity");
  }
  if (!(scale.array() > 0.0).all() || !scale.allFinite() || !mean_.allFinite()) {
    throw ModelError("stability scorer: input.scale must be positive and finite, input.mean finite");
  }
  inv_scale_ = scale.cwiseInverse();
  z_.resize(d);
  if (has_projection()) u_.resize(proj_.rows());
}

void InputStage::set_compression(const Eigen::VectorXd& c) {
  if (c.size() != mean_.size()) {
    throw ModelError("stability scorer: input.log1p_scale has " + std::to_string(c.size()) +
                     " entries, expected " + std::to_string(mean_.size()));
  }
  compressed_.clear();
  inv_compress_ = Eigen::VectorXd::Zero(c.size());
  for (Eigen::Index i = 0; i < c.size(); ++i) {
    if (!std::isfinite(c[i]) || c[i] < 0.0) {
      throw ModelError("stability scorer: input.log1p_scale[" + std::to_string(i) +
                       "] must be finite and >= 0 (0 = not compressed), got " +
                       std::to_string(c[i]));
    }
    if (c[i] > 0.0) {
      compressed_.push_back(static_cast<int>(i));
      inv_compress_[i] = 1.0 / c[i];
    }
  }
}

void InputStage::set_quantiles(const MatrixXdR& qx, const MatrixXdR& qz) {
  if (qx.rows() != mean_.size() || qz.rows() != qx.rows() || qz.cols() != qx.cols()) {
    throw ModelError("stability scorer: input.quantile_x/input.quantile_z must both be [" +
                     std::to_string(mean_.size()) + ", q], got [" + std::to_string(qx.rows()) +
                     ", " + std::to_string(qx.cols()) + "] and [" + std::to_string(qz.rows()) +
                     ", " + std::to_string(qz.cols()) + "]");
  }
  if (qx.cols() < 2) throw ModelError("stability scorer: input.quantile_x needs at least 2 knots");
  if (!qx.allFinite() || !qz.allFinite()) {
    throw ModelError("stability scorer: input.quantile_x/input.quantile_z hold NaN or infinity");
  }
  for (Eigen::Index i = 0; i < qx.rows(); ++i) {
    for (Eigen::Index j = 1; j < qx.cols(); ++j) {
      if (qx(i, j) < qx(i, j - 1)) {
        throw ModelError("stability scorer: quantile knots of feature " + std::to_string(i) +
                         " are not non-decreasing (input.quantile_x[" + std::to_string(i) + ", " +
                         std::to_string(j) + "])");
      }
    }
  }
  qx_ = qx;
  qz_ = qz;
}

const double* InputStage::apply(const double* x) const {
  z_ = Eigen::Map<const Eigen::VectorXd>(x, mean_.size());
  for (const int i : compressed_) z_[i] = std::log1p(std::max(z_[i], 0.0) * inv_compress_[i]);
  if (has_quantiles()) {
    const Eigen::Index q = qx_.cols();
    for (Eigen::Index i = 0; i < z_.size(); ++i) {
      const double* kx = qx_.data() + i * q;  // row-major: row i is contiguous
      const double* kz = qz_.data() + i * q;
      const double v = z_[i];
      if (v <= kx[0]) {
        z_[i] = kz[0];
      } else if (v >= kx[q - 1]) {
        z_[i] = kz[q - 1];
      } else {
        // The last knot <= v; kx[j + 1] > v >= kx[j], so the segment is never empty.
        const Eigen::Index j = (std::upper_bound(kx, kx + q, v) - kx) - 1;
        z_[i] = kz[j] + (v - kx[j]) * (kz[j + 1] - kz[j]) / (kx[j + 1] - kx[j]);
      }
    }
  }
  z_ = (z_ - mean_).cwiseProduct(inv_scale_);
  if (has_projection()) {
    u_.noalias() = proj_ * z_;
    return u_.data();
  }
  return z_.data();
}

namespace {
std::vector<InputStage> one_stage(Eigen::VectorXd mean, Eigen::VectorXd scale,
                                  MatrixXdR projection) {
  std::vector<InputStage> v;
  v.emplace_back(std::move(mean), std::move(scale), std::move(projection));
  return v;
}
std::vector<StabilityScorer::Member> one_member(GmmScorer stable,
                                                std::unique_ptr<GmmScorer> unstable) {
  std::vector<StabilityScorer::Member> v;
  v.push_back(StabilityScorer::Member{0, std::move(stable), std::move(unstable), 1.0});
  return v;
}
}  // namespace

StabilityScorer::StabilityScorer(Eigen::VectorXd mean, Eigen::VectorXd scale, GmmScorer stable,
                                 std::unique_ptr<GmmScorer> unstable, double threshold)
    : StabilityScorer(std::move(mean), std::move(scale), MatrixXdR(), std::move(stable),
                      std::move(unstable), threshold) {}

StabilityScorer::StabilityScorer(Eigen::VectorXd mean, Eigen::VectorXd scale, MatrixXdR projection,
                                 GmmScorer stable, std::unique_ptr<GmmScorer> unstable,
                                 double threshold)
    : threshold_(threshold) {
  const int p = stable.dim();
  if (projection.size() > 0 && projection.rows() != p) {
    throw ModelError("stability scorer: input.projection has " + std::to_string(projection.rows()) +
                     " rows, the mixture has d=" + std::to_string(p));
  }
  if (projection.size() == 0 && (mean.size() != p || scale.size() != p)) {
    throw ModelError("stability scorer: input.mean/input.scale have " +
                     std::to_string(mean.size()) + "/" + std::to_string(scale.size()) +
                     " entries, the mixture has d=" + std::to_string(p));
  }
  if (projection.size() > 0 && (mean.size() != projection.cols() || scale.size() != mean.size())) {
    throw ModelError("stability scorer: input.mean/input.scale have " +
                     std::to_string(mean.size()) + "/" + std::to_string(scale.size()) +
                     " entries, the projection has " + std::to_string(projection.cols()) +
                     " columns");
  }
  stages_ = one_stage(std::move(mean), std::move(scale), std::move(projection));
  members_ = one_member(std::move(stable), std::move(unstable));
  check();
}

StabilityScorer::StabilityScorer(std::vector<InputStage> stages, std::vector<Member> members,
                                 double bias, double threshold)
    : stages_(std::move(stages)), members_(std::move(members)), bias_(bias),
      threshold_(threshold) {
  check();
}

void StabilityScorer::check() const {
  if (stages_.empty() || members_.empty()) {
    throw ModelError("stability scorer: needs at least one input stage and one member");
  }
  for (std::size_t j = 1; j < stages_.size(); ++j) {
    if (stages_[j].dim() != stages_[0].dim()) {
      throw ModelError("stability scorer: stage " + std::to_string(j) + " takes " +
                       std::to_string(stages_[j].dim()) + " features, stage 0 " +
                       std::to_string(stages_[0].dim()));
    }
  }
  const bool ratio = static_cast<bool>(members_.front().unstable);
  for (std::size_t i = 0; i < members_.size(); ++i) {
    const Member& m = members_[i];
    const std::string who = members_.size() > 1 ? "member " + std::to_string(i) + ": " : "";
    if (m.stage < 0 || m.stage >= static_cast<int>(stages_.size())) {
      throw ModelError("stability scorer: " + who + "stage " + std::to_string(m.stage) +
                       " out of range (" + std::to_string(stages_.size()) + " stages)");
    }
    const int p = stages_[m.stage].out_dim();
    if (m.stable.dim() != p) {
      throw ModelError("stability scorer: " + who + "stable mixture has d=" +
                       std::to_string(m.stable.dim()) + ", its input stage gives " +
                       std::to_string(p));
    }
    if (m.unstable && m.unstable->dim() != p) {
      throw ModelError("stability scorer: " + who + "unstable mixture has d=" +
                       std::to_string(m.unstable->dim()) + ", stable mixture d=" +
                       std::to_string(p));
    }
    if (static_cast<bool>(m.unstable) != ratio) {
      throw ModelError("stability scorer: " + who +
                       "every member must have the same mode (density or ratio)");
    }
    if (!(m.weight > 0.0) || !std::isfinite(m.weight)) {
      throw ModelError("stability scorer: " + who + "weight " + std::to_string(m.weight) +
                       " must be positive and finite");
    }
  }
  if (!std::isfinite(bias_)) throw ModelError("stability scorer: bias is not finite");
  if (!std::isfinite(threshold_)) throw ModelError("stability scorer: threshold is not finite");
  out_.assign(stages_.size(), nullptr);
}

bool StabilityScorer::has_projection() const {
  for (const auto& s : stages_) {
    if (s.has_projection()) return true;
  }
  return false;
}

bool StabilityScorer::has_quantiles() const {
  for (const auto& s : stages_) {
    if (s.has_quantiles()) return true;
  }
  return false;
}

double StabilityScorer::score(const double* x) const {
  for (std::size_t j = 0; j < stages_.size(); ++j) out_[j] = stages_[j].apply(x);
  double s = bias_;
  for (const Member& m : members_) {
    const double* u = out_[static_cast<std::size_t>(m.stage)];
    double v = m.stable.log_likelihood(u);
    if (m.unstable) v -= m.unstable->log_likelihood(u);
    s += m.weight * v;
  }
  return s;
}

namespace {

GmmScorer read_mixture(const TensorDict& t, const std::string& p) {
  const Tensor& w = require_tensor_rank(t, p + ".weights", DType::F64, 1);
  const auto k = w.shape[0];
  const Tensor& m = require_tensor_rank(t, p + ".means", DType::F64, 2);
  if (m.shape[0] != k) {
    throw ModelError("tensor '" + p + ".means': expected " + std::to_string(k) +
                     " rows (one per component), got shape " + shape_str(m.shape));
  }
  const auto d = m.shape[1];
  const Tensor& u = require_tensor(t, p + ".precisions_cholesky", DType::F64, {k, d, d});
  try {
    return GmmScorer(static_cast<int>(k), static_cast<int>(d), w.as<double>(), m.as<double>(),
                     u.as<double>());
  } catch (const ModelError& e) {
    throw ModelError("mixture '" + p + "': " + e.what());
  }
}

// The stage under prefix ("" or "stage{j}."): p = the mixtures' dimension, or -1 to take it from
// the projection (ensemble files).
InputStage read_stage(const TensorDict& t, const std::string& pre, std::int64_t p) {
  std::int64_t d = p;
  MatrixXdR projection;
  if (t.count(pre + "input.projection")) {
    const Tensor& pr = require_tensor_rank(t, pre + "input.projection", DType::F64, 2);
    if (p >= 0 && pr.shape[0] != p) {
      throw ModelError("tensor '" + pre + "input.projection': expected " + std::to_string(p) +
                       " rows (the mixtures' dimension), got shape " + shape_str(pr.shape));
    }
    d = pr.shape[1];
    projection = Eigen::Map<const MatrixXdR>(pr.as<double>(), pr.shape[0], d);
  }
  const Tensor& mean = d >= 0 ? require_tensor(t, pre + "input.mean", DType::F64, {d})
                              : require_tensor_rank(t, pre + "input.mean", DType::F64, 1);
  d = mean.shape[0];
  const Tensor& scale = require_tensor(t, pre + "input.scale", DType::F64, {d});
  InputStage stage(Eigen::Map<const Eigen::VectorXd>(mean.as<double>(), d),
                   Eigen::Map<const Eigen::VectorXd>(scale.as<double>(), d), std::move(projection));
  if (t.count(pre + "input.log1p_scale")) {
    const Tensor& c = require_tensor(t, pre + "input.log1p_scale", DType::F64, {d});
    stage.set_compression(Eigen::Map<const Eigen::VectorXd>(c.as<double>(), d));
  }
  if (t.count(pre + "input.quantile_x") || t.count(pre + "input.quantile_z")) {
    const Tensor& qx = require_tensor_rank(t, pre + "input.quantile_x", DType::F64, 2);
    const Tensor& qz = require_tensor(t, pre + "input.quantile_z", DType::F64, qx.shape);
    if (qx.shape[0] != d) {
      throw ModelError("tensor '" + pre + "input.quantile_x': expected " + std::to_string(d) +
                       " rows (one per feature), got shape " + shape_str(qx.shape));
    }
    stage.set_quantiles(Eigen::Map<const MatrixXdR>(qx.as<double>(), qx.shape[0], qx.shape[1]),
                        Eigen::Map<const MatrixXdR>(qz.as<double>(), qz.shape[0], qz.shape[1]));
  }
  return stage;
}

int file_version(const Metadata& meta) {
  auto v = meta.find("agpt.format_version");
  if (v == meta.end()) return -1;  // not given (tests building scorers from arrays)
  try {
    return std::stoi(v->second);
  } catch (const std::exception&) {
    return -1;
  }
}

bool starts_with(const std::string& s, const char* p) { return s.rfind(p, 0) == 0; }

}  // namespace

std::shared_ptr<StabilityScorer> StabilityScorer::from_tensors(const TensorDict& t,
                                                               const Metadata& meta) {
  const std::string& mode = require_meta(meta, "agpt.stability.mode");
  if (mode != "density" && mode != "ratio") {
    throw ModelError("metadata field 'agpt.stability.mode': expected 'density' or 'ratio', got '" +
                     mode + "'");
  }
  const double threshold = require_meta_double(meta, "agpt.threshold");
  const int version = file_version(meta);
  const auto version_str = [&] { return meta.at("agpt.format_version"); };
  // Tensors an older reader would not know: it would ignore them and score something else.
  for (const char* name : {"input.projection", "input.quantile_x", "input.quantile_z"}) {
    if (t.count(name) && version >= 1 && version < 3) {
      throw ModelError(std::string("tensor '") + name + "' needs agpt.format_version 3, the file says " +
                       version_str());
    }
  }
  bool ensemble_tensors = false;
  std::string first_ensemble;
  for (const auto& kv : t) {
    if (starts_with(kv.first, "ensemble.") || starts_with(kv.first, "stage") ||
        starts_with(kv.first, "member")) {
      ensemble_tensors = true;
      first_ensemble = kv.first;
      break;
    }
  }
  if (ensemble_tensors && version >= 1 && version < 4) {
    throw ModelError("tensor '" + first_ensemble + "' (an ensemble) needs agpt.format_version 4, the file says " +
                     version_str());
  }

  if (!ensemble_tensors) {
    GmmScorer stable = read_mixture(t, "stable");
    const std::int64_t p = stable.dim();
    std::unique_ptr<GmmScorer> unstable;
    if (mode == "ratio") {
      unstable = std::make_unique<GmmScorer>(read_mixture(t, "unstable"));
      if (unstable->dim() != p) {
        throw ModelError("tensor 'unstable.means': dimension " + std::to_string(unstable->dim()) +
                         " differs from the stable mixture's " + std::to_string(p));
      }
    } else if (t.count("unstable.weights")) {
      throw ModelError("mode 'density' but the file holds an unstable mixture (unstable.weights)");
    }
    std::vector<InputStage> stages;
    stages.push_back(read_stage(t, "", p));
    std::vector<Member> members;
    members.push_back(Member{0, std::move(stable), std::move(unstable), 1.0});
    return std::make_shared<StabilityScorer>(std::move(stages), std::move(members), 0.0,
                                             threshold);
  }

  for (const char* name : {"stable.weights", "unstable.weights", "input.mean"}) {
    if (t.count(name)) {
      throw ModelError(std::string("an ensemble file must not hold the single-mixture tensor '") +
                       name + "'");
    }
  }
  const Tensor& w = require_tensor_rank(t, "ensemble.weights", DType::F64, 1);
  const auto n_members = w.shape[0];
  if (n_members < 1) throw ModelError("tensor 'ensemble.weights': no members");
  const Tensor& si = require_tensor(t, "ensemble.stage", DType::F64, {n_members});
  const Tensor& b = require_tensor(t, "ensemble.bias", DType::F64, {1});
  std::vector<InputStage> stages;
  while (t.count("stage" + std::to_string(stages.size()) + ".input.mean")) {
    stages.push_back(read_stage(t, "stage" + std::to_string(stages.size()) + ".", -1));
  }
  if (stages.empty()) throw ModelError("ensemble file: missing tensor 'stage0.input.mean'");
  std::vector<Member> members;
  for (std::int64_t i = 0; i < n_members; ++i) {
    const std::string pre = "member" + std::to_string(i);
    const double sj = si.as<double>()[i];
    if (!(sj >= 0.0) || sj != std::floor(sj) || sj >= static_cast<double>(stages.size())) {
      throw ModelError("tensor 'ensemble.stage'[" + std::to_string(i) + "] = " +
                       std::to_string(sj) + ": not a stage index (0.." +
                       std::to_string(stages.size() - 1) + ")");
    }
    GmmScorer stable = read_mixture(t, pre + ".stable");
    std::unique_ptr<GmmScorer> unstable;
    if (mode == "ratio") {
      unstable = std::make_unique<GmmScorer>(read_mixture(t, pre + ".unstable"));
    } else if (t.count(pre + ".unstable.weights")) {
      throw ModelError("mode 'density' but the file holds an unstable mixture (" + pre +
                       ".unstable.weights)");
    }
    members.push_back(
        Member{static_cast<int>(sj), std::move(stable), std::move(unstable), w.as<double>()[i]});
  }
  if (t.count("member" + std::to_string(n_members) + ".stable.weights")) {
    throw ModelError("tensor 'member" + std::to_string(n_members) +
                     ".stable.weights': more members than ensemble.weights has entries");
  }
  return std::make_shared<StabilityScorer>(std::move(stages), std::move(members),
                                           b.as<double>()[0], threshold);
}

}  // namespace agpt
