// libFuzzer target: the candump -L log reader, gyro::bus::read_candump(std::istream&) over
// the whole input and parse_candump_line on its first line.  Defined reaction: records
// and line-numbered errors, never an exception.
// Invariants: every well-formed line is counted once (records + errors <= lines), every
// error names its line ("line N: ..."), and every record survives the writer: formatted
// with format_candump_line it parses back to the same time, interface and frame.
#include <cstddef>
#include <cstdint>
#include <sstream>
#include <string>
#include <string_view>

#include "fuzz_common.hpp"
#include "gyro/bus/candump.hpp"

using namespace gyro::bus;

namespace {
void check_round_trip(const LogRecord& r) {
  FUZZ_CHECK(r.time_us >= 0);
  const std::string line = format_candump_line(r);
  LogRecord back;
  std::string why;
  FUZZ_CHECK(parse_candump_line(line, back, why));
  FUZZ_CHECK(back.time_us == r.time_us);
  FUZZ_CHECK(back.interface == r.interface);
  FUZZ_CHECK(back.frame == r.frame);
  FUZZ_CHECK(r.frame.valid());
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);

  std::string why;
  LogRecord one;
  const std::string_view first = text.substr(0, text.find('\n'));
  if (parse_candump_line(first, one, why)) check_round_trip(one);

  std::istringstream in{std::string(text)};
  const LogReadResult res = read_candump(in);
  FUZZ_CHECK(res.records.size() + res.errors.size() <= res.lines);
  for (const LogError& e : res.errors) {
    FUZZ_CHECK(e.line >= 1 && e.line <= res.lines);
    FUZZ_CHECK(e.message.rfind("line " + std::to_string(e.line) + ": ", 0) == 0);
  }
  for (const LogRecord& r : res.records) check_round_trip(r);
  return 0;
}
