// Amplitude spectra of sampled records (FFTW).  Not real-time: allocates and plans.
#pragma once

#include <vector>

namespace gyro {

struct Spectrum {
  std::vector<double> f_Hz;
  std::vector<double> magnitude;  // |X(f)|, one-sided
};

// One-sided amplitude spectrum.  window: rectangular (the paper) or Hann; pad: zero-pad to
// at least pad_factor * n points (1: none, as the paper does).
Spectrum amplitude_spectrum(const std::vector<double>& s, double fs_Hz, bool hann = false,
                            int pad_factor = 1);

// Frequency of the largest bin, no window, no padding, DC excluded (the paper's method).
double largest_bin_frequency(const std::vector<double>& s, double fs_Hz);

// Frequencies of the `count` largest local maxima of the plain spectrum, largest first.
std::vector<double> largest_peaks(const std::vector<double>& s, double fs_Hz, int count);

// Peak frequency refined: Hann window, 8x zero padding, Gaussian (log-parabolic)
// interpolation around the largest bin.  Error far below one bin for a clean tone.
double interpolated_peak_frequency(const std::vector<double>& s, double fs_Hz);

}  // namespace gyro
