#include "gyro/model/rotation.hpp"

#include <cmath>
#include <stdexcept>

#include "gyro/model/device.hpp"

namespace gyro {

RotationProfile RotationProfile::constant(double rate) {
  RotationProfile p;
  RotationTerm t;
  t.kind = RotationTerm::Kind::Constant;
  t.a = rate;
  p.add(t);
  return p;
}

RotationProfile RotationProfile::realistic() {
  RotationProfile p = constant(deg2rad(1000));
  RotationTerm s;
  s.kind = RotationTerm::Kind::Sine;
  s.a = deg2rad(200);
  s.f = 10;
  p.add(s);
  return p;
}

RotationProfile& RotationProfile::add(const RotationTerm& t) {
  auto bad = [](const char* f) { throw std::invalid_argument(std::string("rotation.") + f); };
  if (!std::isfinite(t.a)) bad("rate: must be finite");
  if (!std::isfinite(t.t0) || !std::isfinite(t.t1)) bad("time: must be finite");
  if (t.kind == RotationTerm::Kind::Step && !(t.rise > 0 && std::isfinite(t.rise)))
    bad("rise_s: must be finite and > 0");
  if (t.kind == RotationTerm::Kind::Ramp && !(t.t1 >= t.t0)) bad("t1_s: must be >= t0_s");
  if (t.kind == RotationTerm::Kind::Sine && !(std::isfinite(t.f) && t.f >= 0 &&
                                              std::isfinite(t.phase)))
    bad("freq_Hz: must be finite and >= 0");
  terms_.push_back(t);
  return *this;
}

bool RotationProfile::is_constant() const {
  for (const auto& k : terms_)
    if (k.kind != RotationTerm::Kind::Constant) return false;
  return true;
}

namespace {
// Linear rise from 0 to 1 between t0 and t0 + T: value, derivative, integral.
double ramp01(double t, double t0, double T) {
  if (t <= t0) return 0;
  if (t >= t0 + T) return 1;
  return (t - t0) / T;
}
double ramp01_int(double t, double t0, double T) {
  if (t <= t0) return 0;
  if (t >= t0 + T) return 0.5 * T + (t - t0 - T);
  const double s = t - t0;
  return 0.5 * s * s / T;
}
}  // namespace

double RotationProfile::rate(double t) const {
  double w = 0;
  for (const auto& k : terms_) {
    switch (k.kind) {
      case RotationTerm::Kind::Constant: w += k.a; break;
      case RotationTerm::Kind::Step: w += k.a * ramp01(t, k.t0, k.rise); break;
      case RotationTerm::Kind::Ramp: w += k.a * (std::clamp(t, k.t0, k.t1) - k.t0); break;
      case RotationTerm::Kind::Sine: w += k.a * std::sin(2 * kPi * k.f * t + k.phase); break;
    }
  }
  return w;
}

double RotationProfile::rate_dot(double t) const {
  double w = 0;
  for (const auto& k : terms_) {
    switch (k.kind) {
      case RotationTerm::Kind::Constant: break;
      case RotationTerm::Kind::Step:
        if (t > k.t0 && t < k.t0 + k.rise) w += k.a / k.rise;
        break;
      case RotationTerm::Kind::Ramp:
        if (t > k.t0 && t < k.t1) w += k.a;
        break;
      case RotationTerm::Kind::Sine:
        w += k.a * 2 * kPi * k.f * std::cos(2 * kPi * k.f * t + k.phase);
        break;
    }
  }
  return w;
}

double RotationProfile::integral(double t) const {
  double s = 0;
  for (const auto& k : terms_) {
    switch (k.kind) {
      case RotationTerm::Kind::Constant: s += k.a * t; break;
      case RotationTerm::Kind::Step: s += k.a * ramp01_int(t, k.t0, k.rise); break;
      case RotationTerm::Kind::Ramp: {
        const double T = k.t1 - k.t0;
        if (t <= k.t0) break;
        if (t <= k.t1) {
          s += 0.5 * k.a * (t - k.t0) * (t - k.t0);
        } else {
          s += 0.5 * k.a * T * T + k.a * T * (t - k.t1);
        }
        break;
      }
      case RotationTerm::Kind::Sine: {
        const double w = 2 * kPi * k.f;
        if (w == 0) {
          s += k.a * std::sin(k.phase) * t;
        } else {
          s += k.a * (std::cos(k.phase) - std::cos(w * t + k.phase)) / w;
        }
        break;
      }
    }
  }
  return s;
}

}  // namespace gyro
