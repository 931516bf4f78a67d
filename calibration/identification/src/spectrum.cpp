#include "gyro/identification/spectrum.hpp"

#include <fftw3.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <mutex>
#include <stdexcept>

#include "gyro/model/device.hpp"

namespace gyro {

namespace {
struct FftwFree {
  void operator()(void* p) const { fftw_free(p); }
};
std::mutex& planner_mutex() {
  static std::mutex m;
  return m;
}
}  // namespace

Spectrum amplitude_spectrum(const std::vector<double>& s, double fs, bool hann, int pad) {
  const std::size_t n = s.size();
  if (n < 4) throw std::invalid_argument("spectrum: fewer than 4 samples");
  std::size_t nfft = n;
  if (pad > 1) {
    nfft = 1;
    while (nfft < n * static_cast<std::size_t>(pad)) nfft <<= 1;
  }
  std::unique_ptr<double, FftwFree> in(static_cast<double*>(fftw_malloc(sizeof(double) * nfft)));
  std::unique_ptr<fftw_complex, FftwFree> out(
      static_cast<fftw_complex*>(fftw_malloc(sizeof(fftw_complex) * (nfft / 2 + 1))));
  double mean = 0;
  for (double v : s) mean += v;
  mean /= static_cast<double>(n);
  for (std::size_t k = 0; k < nfft; ++k) {
    double v = 0;
    if (k < n) {
      // The paper takes the raw FFT; removing the mean only changes the DC bin.
      const double w = hann ? 0.5 * (1 - std::cos(2 * kPi * static_cast<double>(k) / static_cast<double>(n - 1))) : 1.0;
      v = w * (s[k] - (hann ? mean : 0.0));
    }
    in.get()[k] = v;
  }
  // FFTW's planner is not thread-safe (only fftw_execute is): identifications run on
  // several threads at once (gyro-sim lot, the runner's worker beside the analysis).
  fftw_plan plan;
  {
    const std::lock_guard<std::mutex> lock(planner_mutex());
    plan = fftw_plan_dft_r2c_1d(static_cast<int>(nfft), in.get(), out.get(), FFTW_ESTIMATE);
  }
  fftw_execute(plan);
  {
    const std::lock_guard<std::mutex> lock(planner_mutex());
    fftw_destroy_plan(plan);
  }
  Spectrum sp;
  sp.f_Hz.resize(nfft / 2 + 1);
  sp.magnitude.resize(nfft / 2 + 1);
  for (std::size_t k = 0; k <= nfft / 2; ++k) {
    sp.f_Hz[k] = fs * static_cast<double>(k) / static_cast<double>(nfft);
    sp.magnitude[k] = std::hypot(out.get()[k][0], out.get()[k][1]);
  }
  return sp;
}

double largest_bin_frequency(const std::vector<double>& s, double fs) {
  const Spectrum sp = amplitude_spectrum(s, fs);
  const auto it = std::max_element(sp.magnitude.begin() + 1, sp.magnitude.end());
  return sp.f_Hz[static_cast<std::size_t>(it - sp.magnitude.begin())];
}

std::vector<double> largest_peaks(const std::vector<double>& s, double fs, int count) {
  const Spectrum sp = amplitude_spectrum(s, fs);
  std::vector<std::pair<double, double>> peaks;  // (magnitude, f)
  for (std::size_t k = 1; k + 1 < sp.magnitude.size(); ++k)
    if (sp.magnitude[k] > sp.magnitude[k - 1] && sp.magnitude[k] >= sp.magnitude[k + 1])
      peaks.emplace_back(sp.magnitude[k], sp.f_Hz[k]);
  std::sort(peaks.begin(), peaks.end(), [](auto& a, auto& b) { return a.first > b.first; });
  std::vector<double> f;
  for (int i = 0; i < count && i < static_cast<int>(peaks.size()); ++i) f.push_back(peaks[i].second);
  return f;
}

double interpolated_peak_frequency(const std::vector<double>& s, double fs) {
  const Spectrum sp = amplitude_spectrum(s, fs, true, 8);
  const auto it = std::max_element(sp.magnitude.begin() + 1, sp.magnitude.end() - 1);
  const std::size_t k = static_cast<std::size_t>(it - sp.magnitude.begin());
  const double a = std::log(std::max(sp.magnitude[k - 1], 1e-300));
  const double b = std::log(std::max(sp.magnitude[k], 1e-300));
  const double c = std::log(std::max(sp.magnitude[k + 1], 1e-300));
  const double den = a - 2 * b + c;
  const double delta = den != 0 ? 0.5 * (a - c) / den : 0.0;
  return sp.f_Hz[k] + delta * (sp.f_Hz[1] - sp.f_Hz[0]);
}

}  // namespace gyro
