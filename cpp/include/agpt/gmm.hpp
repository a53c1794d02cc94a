// Gaussian mixture log-likelihood of one sample, f64, any number of components K and dimension d.
#pragma once

#include "agpt/common.hpp"

#include <memory>
#include <vector>

namespace agpt {

/// log p(x) under a full-covariance Gaussian mixture, computed as scikit-learn does it but with
/// everything that does not depend on x precomputed at construction: the precision Cholesky
/// factors of all components stacked into one (K*d x d) matrix, so a call is one matrix-vector
/// product, K squared norms and a max-shifted log-sum-exp.
///
/// Not thread-safe: each instance owns its workspace. Real-time: log_likelihood() allocates nothing.
class GmmScorer {
 public:
  /// weights [K], means [K, d] row-major, precisions_cholesky [K, d, d] row-major: scikit-learn's
  /// GaussianMixture(covariance_type="full").precisions_cholesky_ (upper triangular factors U with
  /// U U^T = inverse covariance). Throws ModelError on bad shapes or values.
  GmmScorer(int n_components, int dim, const double* weights, const double* means,
            const double* precisions_cholesky);

  /// Same from covariances [K, d, d]; the factors are computed here (Cholesky, triangular inverse).
  static GmmScorer from_covariances(int n_components, int dim, const double* weights,
                                    const double* means, const double* covariances);

  /// Real-time. log p(x) for one sample x[d]; x must be finite (not checked here).
  double log_likelihood(const double* x) const;

  int n_components() const { return k_; }
  int dim() const { return d_; }

 private:
  int k_ = 0;
  int d_ = 0;
  MatrixXdR w_t_;              // (K*d, d): row k*d+j is column j of component k's factor
  Eigen::VectorXd offset_;     // (K*d): mu_k^T U_k stacked
  Eigen::VectorXd log_norm_;   // (K): log w_k + log|U_k| - d/2 log(2 pi)
  mutable Eigen::VectorXd y_;  // workspace (K*d)
  mutable Eigen::VectorXd lp_; // workspace (K)
};

/// One input chain of a stability model: raw features x[d] -> the mixtures' input u[p]:
/// per-feature compression (optional: log1p and/or a piecewise-linear knot map), the
/// standardisation z = (x - mean) / scale, an optional learned linear projection u = P z.
///
/// Not thread-safe (owns its workspace). Real-time: apply() allocates nothing.
class InputStage {
 public:
  /// projection empty: u = z (p = d); else P [p, d].
  InputStage(Eigen::VectorXd mean, Eigen::VectorXd scale, MatrixXdR projection);

  /// Compress heavy-tailed features before the standardisation: x_i <- log1p(max(x_i, 0) / c_i)
  /// where c_i > 0; c_i = 0 leaves feature i as it is. Tactile pressures span two decades and
  /// a Gaussian on the raw values is dominated by the few large readings.
  void set_compression(const Eigen::VectorXd& c);

  /// Map each feature (after the log1p compression, before the standardisation) by a
  /// piecewise-linear map through the knots (qx[i, j], qz[i, j]), j = 0..q-1: qx rows
  /// non-decreasing (ties allowed), qz free (monotone for a Gaussianising map, not for a
  /// per-feature log-odds map); below qx[i, 0] the value is qz[i, 0],
  /// from qx[i, q-1] on qz[i, q-1]; inside, the segment [qx[i, j], qx[i, j+1]) with j the last
  /// knot <= x. Bounded outputs: one far reading cannot dominate a Gaussian.
  void set_quantiles(const MatrixXdR& qx, const MatrixXdR& qz);

  /// Real-time. u for x[dim()]; the pointer stays valid until the next apply().
  const double* apply(const double* x) const;

  int dim() const { return static_cast<int>(mean_.size()); }
  int out_dim() const { return has_projection() ? static_cast<int>(proj_.rows()) : dim(); }
  bool has_projection() const { return proj_.size() > 0; }
  bool has_quantiles() const { return qx_.size() > 0; }

 private:
  Eigen::VectorXd mean_;
  Eigen::VectorXd inv_scale_;
  std::vector<int> compressed_;       // features that get log1p(max(x, 0) / c)
  Eigen::VectorXd inv_compress_;      // 1 / c per feature (0 where not compressed)
  MatrixXdR qx_, qz_;                 // quantile knots [d, q] (empty: none)
  MatrixXdR proj_;                    // projection [p, d] (empty: none)
  mutable Eigen::VectorXd z_;  // workspace [d]
  mutable Eigen::VectorXd u_;  // workspace [p] (projection only)
};

/// What the controller's stability check runs: one or more members, each a mixture on the
/// output of an input stage (InputStage), scored as the density log p_stable(u) (the paper's
/// one-class form) or the class-conditional log-likelihood ratio log p_stable(u) - log
/// p_unstable(u); the score is bias + sum_i w_i member_i (one member of weight 1 and bias 0 for
/// the single-mixture files of format versions 1 to 3); "stable" when above the threshold.
class StabilityScorer {
 public:
  enum class Mode { Density, Ratio };

  struct Member {
    int stage;
    GmmScorer stable;
    std::unique_ptr<GmmScorer> unstable;  // null in density mode
    double weight;
  };

  /// One member, no projection: the mixtures have dim() dimensions.
  StabilityScorer(Eigen::VectorXd mean, Eigen::VectorXd scale, GmmScorer stable,
                  std::unique_ptr<GmmScorer> unstable, double threshold);
  /// One member with a projection P [p, d]: the mixtures have p dimensions, the input d = P's
  /// columns.
  StabilityScorer(Eigen::VectorXd mean, Eigen::VectorXd scale, MatrixXdR projection,
                  GmmScorer stable, std::unique_ptr<GmmScorer> unstable, double threshold);
  /// An ensemble: stages with the same input dimension, members all of one mode, each on the
  /// stage it names, with a positive finite weight.
  StabilityScorer(std::vector<InputStage> stages, std::vector<Member> members, double bias,
                  double threshold);

  /// Builds from the tensors of a stability file. Single-mixture layout: input.mean,
  /// input.scale, stable.{weights, means, precisions_cholesky}, in ratio mode unstable.{...},
  /// and optionally input.log1p_scale [d] (see set_compression), input.quantile_x /
  /// input.quantile_z [d, q] (see set_quantiles) and input.projection [p, d] (the last three
  /// need agpt.format_version >= 3 when the metadata gives a version: an older core would
  /// ignore them and mis-score). Ensemble layout (agpt.format_version >= 4): stage{j}.input.*
  /// as above for each stage j, member{i}.stable.* / member{i}.unstable.*, ensemble.weights
  /// [M], ensemble.stage [M] (stage indices) and ensemble.bias [1].
  static std::shared_ptr<StabilityScorer> from_tensors(const TensorDict& t, const Metadata& meta);

  /// Of the first (single-member: the only) stage; see InputStage.
  void set_compression(const Eigen::VectorXd& c) { stages_.at(0).set_compression(c); }
  void set_quantiles(const MatrixXdR& qx, const MatrixXdR& qz) {
    stages_.at(0).set_quantiles(qx, qz);
  }

  /// Real-time. Higher = more stable. x[dim()] must be finite (not checked here).
  double score(const double* x) const;

  int dim() const { return stages_.front().dim(); }
  /// The first member's mixture dimension (its stage's projection rows, or dim()).
  int mixture_dim() const { return members_.front().stable.dim(); }
  bool has_projection() const;
  bool has_quantiles() const;
  int n_members() const { return static_cast<int>(members_.size()); }
  int n_stages() const { return static_cast<int>(stages_.size()); }
  double bias() const { return bias_; }
  Mode mode() const { return members_.front().unstable ? Mode::Ratio : Mode::Density; }
  double threshold() const { return threshold_; }

 private:
  void check() const;

  std::vector<InputStage> stages_;
  std::vector<Member> members_;
  double bias_ = 0.0;
  double threshold_;
  mutable std::vector<const double*> out_;  // workspace: each stage's output (no allocation)
};

}  // namespace agpt
