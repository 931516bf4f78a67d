// candump `-L` log lines (can-utils' log file format, also read by canplayer, log2asc and
// python-can):
//   (1699999999.123456) vcan0 123#DEADBEEF        classic, 11-bit ID (3 hex digits)
//   (1699999999.123456) vcan0 12345678#DEADBEEF   classic, 29-bit ID (8 hex digits)
//   (1699999999.123456) vcan0 123#R               remote request (optionally #R<len>)
//   (1699999999.123456) vcan0 20000080#0000000000000000   error frame (CAN_ERR_FLAG)
//   (1699999999.123456) vcan0 123##1DEADBEEF      CAN FD: one hex digit of flags
//                                                  (BRS 1, ESI 2, FDF 4), then data
// The writer prints upper-case hex as candump does.  The reader also accepts lower case,
// '.' between data bytes, the classic `_<dlc>` suffix (ignored) and a trailing T/R
// direction token (ignored); anything else is an error naming the line.
#pragma once

#include <cstdint>
#include <iosfwd>
#include <string>
#include <string_view>
#include <vector>

#include "gyro/bus/can_frame.hpp"

namespace gyro::bus {

struct LogRecord {
  std::int64_t time_us = 0;  // microseconds since the epoch (or any origin), >= 0
  std::string interface = "vcan0";
  CanFrame frame;
};

// "(sec.usec) iface frame" without a newline.
std::string format_candump_line(const LogRecord& r);
// Just the frame part, e.g. "123##1DEADBEEF" (what cansend takes).
std::string format_candump_frame(const CanFrame& f);

// Parses one line (no newline).  On failure returns false and sets `why`.
bool parse_candump_line(std::string_view line, LogRecord& out, std::string& why);
// Parses the frame part ("123#DEADBEEF", as cansend takes it).
bool parse_candump_frame(std::string_view text, CanFrame& out, std::string& why);

struct LogError {
  std::size_t line = 0;  // 1-based
  std::string message;   // "line 7: bad data hex ..." style, ready to print
};

struct LogReadResult {
  std::vector<LogRecord> records;  // every well-formed line, in order
  std::vector<LogError> errors;    // malformed lines (reading continues past them)
  std::size_t lines = 0;
  bool ok() const { return errors.empty(); }
};

// Reads a whole log.  Blank lines are skipped.  A final line without a newline that
// does not parse is reported as truncated.  Never throws on content.
LogReadResult read_candump(std::istream& in);
LogReadResult read_candump_file(const std::string& path);  // unreadable file -> error

// Appends lines to a stream; `flush_every` lines are followed by a flush (1 = each line)
// so that a crash loses little.
class CandumpWriter {
 public:
  explicit CandumpWriter(std::ostream& out, std::size_t flush_every = 64);
  ~CandumpWriter();
  bool write(const LogRecord& r);  // false once the stream failed
  bool write(std::int64_t time_us, const std::string& iface, const CanFrame& f);
  bool flush();
  std::size_t lines() const { return lines_; }

 private:
  std::ostream& out_;
  std::size_t flush_every_;
  std::size_t lines_ = 0;
};

}  // namespace gyro::bus
