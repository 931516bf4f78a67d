// libFuzzer target: the bench CSV record reader, gyro::read_csv_record(std::istream&,
// source).  Defined reaction: a MeasuredRecord, or a gyro::RecordError whose message
// names the source; any other exception escapes and libFuzzer reports it as a crash.
// Invariants on success: the record passes validate(), and write_csv_record writes what
// read_csv_record reads back exactly (same samples, rate, voltages and metadata).
#include <cstddef>
#include <cstdint>
#include <sstream>
#include <string>

#include "fuzz_common.hpp"
#include "gyro/records/record_io.hpp"

using gyro::MeasuredRecord;
using gyro::RecordError;

namespace {
bool same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size()) return false;
  for (std::size_t k = 0; k < a.size(); ++k)
    if (!(a[k] == b[k])) return false;  // all finite: == is exact
  return true;
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string source = "fuzz.csv";
  std::istringstream in{std::string(reinterpret_cast<const char*>(data), size)};
  MeasuredRecord r;
  try {
    r = gyro::read_csv_record(in, source);
  } catch (const RecordError& e) {
    FUZZ_CHECK(std::string(e.what()).rfind(source, 0) == 0);
    return 0;
  }
  r.validate();  // must not throw: the reader already refused what validate() refuses
  (void)r.mean_rate_Hz();
  for (const char* key : {"sample_rate_hz", "mass_kg", "nominal_stiffness_N_per_m"})
    FUZZ_CHECK(r.meta_number(key, 1.0) > 0);  // the reader checked these three

  std::ostringstream out;
  gyro::write_csv_record(out, r);
  std::istringstream back_in(out.str());
  const MeasuredRecord back = gyro::read_csv_record(back_in, source);  // must not throw
  FUZZ_CHECK(same_bits(back.t_s, r.t_s));
  FUZZ_CHECK(same_bits(back.x_m, r.x_m));
  FUZZ_CHECK(same_bits(back.y_m, r.y_m));
  FUZZ_CHECK(same_bits(back.omega_rad_per_s, r.omega_rad_per_s));
  FUZZ_CHECK(back.V.size() == r.V.size());
  for (std::size_t k = 0; k < r.V.size(); ++k)
    for (int i = 0; i < 4; ++i)
      FUZZ_CHECK(back.V[k].Vx[i] == r.V[k].Vx[i] && back.V[k].Vy[i] == r.V[k].Vy[i]);
  FUZZ_CHECK(back.metadata == r.metadata);
  return 0;
}
