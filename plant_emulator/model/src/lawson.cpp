#include "gyro/model/lawson.hpp"

#include <unsupported/Eigen/MatrixFunctions>

namespace gyro {

void LinearPropagator::set(const Eigen::Matrix4d& A, double w, double h) {
  h_ = h;
  Eigen::Vector4d sc;
  sc << 1, 1, 1 / w, 1 / w;  // z = S u
  const Eigen::Matrix4d As = sc.asDiagonal() * A * sc.cwiseInverse().asDiagonal();
  const Eigen::Matrix4d Es = (As * (0.5 * h)).exp();
  E1_ = sc.cwiseInverse().asDiagonal() * Es * sc.asDiagonal();
  E2_ = E1_ * E1_;
}

}  // namespace gyro
