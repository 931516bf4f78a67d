// Measured records: the CSV reader and writer.
#include <gtest/gtest.h>

#include <random>
#include <sstream>

#include "gyro/records/record_io.hpp"

using namespace gyro;

namespace {

// ---------------------------------------------------------------- CSV reader -------
MeasuredRecord parse(const std::string& text) {
  std::istringstream in(text);
  return read_csv_record(in, "rec.csv");
}

std::string error_of(const std::string& text) {
  try {
    parse(text);
  } catch (const RecordError& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(RecordCsv, ReadsMetadataColumnsAndVoltages) {
  const auto r = parse(
      "# bench run 7\n# sample_rate_hz=200000\n# mass_kg = 4.1e-10\n"
      "t,y,x,omega,vx1,vx2,vx3,vx4,vy1,vy2,vy3,vy4,temp\n"
      "0,2e-9,1e-7,300,1,2,3,4,5,6,7,8,25\n"
      "5e-6,3e-9,0.9e-7,300,0,0,0,0,0,0,0,0,25\n");
  ASSERT_EQ(r.size(), 2u);
  EXPECT_DOUBLE_EQ(r.x_m[0], 1e-7);
  EXPECT_DOUBLE_EQ(r.y_m[1], 3e-9);
  EXPECT_DOUBLE_EQ(r.omega(1), 300);
  ASSERT_TRUE(r.driven());
  EXPECT_DOUBLE_EQ(r.V[0].Vx[3], 4);
  EXPECT_DOUBLE_EQ(r.V[0].Vy[0], 5);
  EXPECT_DOUBLE_EQ(r.meta_number("sample_rate_hz", 0), 200000);
  EXPECT_DOUBLE_EQ(r.meta_number("mass_kg", 0), 4.1e-10);
  ASSERT_EQ(r.warnings.size(), 1u);  // temp ignored, said so
}

// A front-end capture as tools/diag/capture.sh writes it: unit-suffixed column names and
// the record header as metadata.
TEST(RecordCsv, ReadsACaptureAsTheDiagnosticsSaveIt) {
  const auto r = parse(
      "# record_id=5\n# samples=2\n# sample_rate_Hz=200000.0\n# release_time_ns=1134500000\n"
      "# zero_x_m=2.99e-09\n# zero_y_m=-2.01e-09\nt_s,x_m,y_m\n0,1e-7,0\n5e-06,9.5e-08,1e-10\n");
  ASSERT_EQ(r.size(), 2u);
  EXPECT_DOUBLE_EQ(r.t_s[1], 5e-6);
  EXPECT_DOUBLE_EQ(r.x_m[1], 9.5e-8);
  EXPECT_DOUBLE_EQ(r.y_m[1], 1e-10);
  EXPECT_TRUE(r.warnings.empty());
  EXPECT_DOUBLE_EQ(r.meta_number("zero_x_m", 0), 2.99e-9);
  EXPECT_NE(error_of("# sample_rate_Hz=-3\nt_s,x_m,y_m\n0,0,0\n").find("sample_rate_Hz"), std::string::npos);
  EXPECT_NE(error_of("t_s,x,y,t\n0,0,0,0\n").find("appears twice"), std::string::npos);
}

TEST(RecordCsv, RoundTripsExactly) {
  MeasuredRecord r;
  r.source = "x";
  r.metadata["sample_rate_hz"] = "200000";
  std::mt19937_64 g(3);
  std::normal_distribution<double> n(0, 1e-7);
  for (int k = 0; k < 50; ++k) {
    r.t_s.push_back(k * 5e-6);
    r.x_m.push_back(n(g));
    r.y_m.push_back(n(g));
    r.omega_rad_per_s.push_back(100 + k);
  }
  std::ostringstream out;
  write_csv_record(out, r);
  const auto back = parse(out.str());
  EXPECT_EQ(back.t_s, r.t_s);
  EXPECT_EQ(back.x_m, r.x_m);
  EXPECT_EQ(back.y_m, r.y_m);
  EXPECT_EQ(back.omega_rad_per_s, r.omega_rad_per_s);
  EXPECT_EQ(back.metadata, r.metadata);
}

TEST(RecordCsv, BadInputNamesLineAndField) {
  EXPECT_NE(error_of("t,x\n0,1\n").find("rec.csv:1: missing required column 'y'"), std::string::npos);
  EXPECT_NE(error_of("t,x,y\n0,1e-7,0\n5e-6,abc,0\n").find("rec.csv:3: column 'x': 'abc' is not a number"),
            std::string::npos);
  EXPECT_NE(error_of("t,x,y\n0,1e-7,0\n0,1e-7,0\n").find("rec.csv:3: column 't': time 0 does not increase"),
            std::string::npos);
  EXPECT_NE(error_of("t,x,y\n0,1e-7,0\n5e-6,nan,0\n").find("rec.csv:3: column 'x': nan is not finite"),
            std::string::npos);
  EXPECT_NE(error_of("t,x,y\n0,1e-7\n").find("rec.csv:2: 2 cells, the header (line 1) has 3"), std::string::npos);
  EXPECT_NE(error_of("t,x,y,x\n").find("rec.csv:1: column 'x' appears twice"), std::string::npos);
  EXPECT_NE(error_of("t,x,y,vx1\n").find("all eight voltage columns"), std::string::npos);
  EXPECT_NE(error_of("0,1e-7,0\n").find("rec.csv:1: expected a header row"), std::string::npos);
  EXPECT_NE(error_of("# only a comment\n").find("no header row"), std::string::npos);
  EXPECT_NE(error_of("t,x,y\n").find("rec.csv:1: header but no data rows"), std::string::npos);
  EXPECT_NE(error_of("# mass_kg=heavy\nt,x,y\n").find("rec.csv:1: metadata mass_kg: 'heavy'"), std::string::npos);
  EXPECT_NE(error_of("t,x,y\n0,1e-7,0\n# late\n").find("rec.csv:3: comment after the header"), std::string::npos);
}

}  // namespace
