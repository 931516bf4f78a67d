#include "gyro/bus/candump.hpp"

#include <cstdio>
#include <fstream>
#include <istream>
#include <ostream>

namespace gyro::bus {

namespace {

constexpr char kHex[] = "0123456789ABCDEF";

int hexval(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

void put_hex(std::string& s, std::uint32_t v, int digits) {
  for (int i = digits - 1; i >= 0; --i) s.push_back(kHex[(v >> (4 * i)) & 0xF]);
}

// Data bytes as hex pairs, optionally separated by '.'.  Returns false with `why`.
bool parse_data(std::string_view s, std::size_t max, CanFrame& f, std::string& why) {
  std::size_t n = 0, i = 0;
  while (i < s.size()) {
    if (s[i] == '.') {
      ++i;
      continue;
    }
    if (i + 1 >= s.size()) {
      why = "odd number of data hex digits";
      return false;
    }
    const int hi = hexval(s[i]), lo = hexval(s[i + 1]);
    if (hi < 0 || lo < 0) {
      why = "bad data hex '" + std::string(s.substr(i, 2)) + "'";
      return false;
    }
    if (n >= max) {
      why = "more than " + std::to_string(max) + " data bytes";
      return false;
    }
    f.data[n++] = static_cast<std::uint8_t>(hi << 4 | lo);
    i += 2;
  }
  f.len = static_cast<std::uint8_t>(n);
  return true;
}

}  // namespace

std::string format_candump_frame(const CanFrame& f) {
  std::string s;
  s.reserve(16 + 2 * f.len);
  if (f.error)
    put_hex(s, kCanErrFlag | (f.id & kCanEffMask), 8);
  else if (f.extended)
    put_hex(s, f.id & kCanEffMask, 8);
  else
    put_hex(s, f.id & kCanSffMask, 3);
  s.push_back('#');
  const std::size_t len = f.len > kCanFdMaxLen ? kCanFdMaxLen : f.len;
  if (f.fd) {
    s.push_back('#');
    s.push_back(kHex[f.fd_flags() & 0xF]);
  } else if (f.rtr) {
    s.push_back('R');
    if (len > 0) s.push_back(kHex[len & 0xF]);
    return s;
  }
  for (std::size_t i = 0; i < len; ++i) put_hex(s, f.data[i], 2);
  return s;
}

std::string format_candump_line(const LogRecord& r) {
  char ts[48];
  const std::int64_t t = r.time_us < 0 ? 0 : r.time_us;
  std::snprintf(ts, sizeof ts, "(%010lld.%06lld) ", static_cast<long long>(t / 1000000),
                static_cast<long long>(t % 1000000));
  return ts + r.interface + " " + format_candump_frame(r.frame);
}

namespace {

// The text before '#': 3 hex digits (11-bit), or 8 (29-bit, or an error frame's class).
bool parse_candump_id(std::string_view idtxt, CanFrame& f, std::string& why) {
  if (idtxt.size() != 3 && idtxt.size() != 8) {
    why = "CAN ID must have 3 (11-bit) or 8 (29-bit) hex digits, got '" + std::string(idtxt) +
          "'";
    return false;
  }
  std::uint32_t id = 0;
  for (char c : idtxt) {
    const int v = hexval(c);
    if (v < 0) {
      why = "bad hex in CAN ID '" + std::string(idtxt) + "'";
      return false;
    }
    id = id << 4 | static_cast<std::uint32_t>(v);
  }
  if (idtxt.size() == 3) {
    if (id > kCanSffMask) {
      why = "11-bit CAN ID above 7FF: '" + std::string(idtxt) + "'";
      return false;
    }
    f.id = id;
  } else if (id & kCanErrFlag) {
    if (id & (kCanEffFlag | kCanRtrFlag)) {
      why = "error frame ID with EFF/RTR bits: '" + std::string(idtxt) + "'";
      return false;
    }
    f.error = true;
    f.id = id & kCanEffMask;
  } else {
    if (id > kCanEffMask) {
      why = "29-bit CAN ID above 1FFFFFFF: '" + std::string(idtxt) + "'";
      return false;
    }
    f.extended = true;
    f.id = id;
  }
  return true;
}

// After "##": one flags digit (BRS, ESI), then the data, of a valid CAN FD length.
bool parse_candump_fd(std::string_view rest, CanFrame& f, std::string& why) {
  if (f.error) {
    why = "error frames are not CAN FD";
    return false;
  }
  if (rest.size() < 2 || hexval(rest[1]) < 0) {
    why = "CAN FD frame needs one flags hex digit after '##'";
    return false;
  }
  const int flags = hexval(rest[1]);
  f.fd = true;
  f.brs = flags & kCanFdBrs;
  f.esi = flags & kCanFdEsi;
  if (!parse_data(rest.substr(2), kCanFdMaxLen, f, why)) return false;
  if (!is_valid_fd_length(f.len)) {
    why = "CAN FD length " + std::to_string(f.len) +
          " is not one of 0-8, 12, 16, 20, 24, 32, 48, 64";
    return false;
  }
  return true;
}

// After "#R": an optional length digit 0..8.
bool parse_candump_rtr(std::string_view rest, CanFrame& f, std::string& why) {
  if (f.error) {
    why = "error frames are not remote requests";
    return false;
  }
  f.rtr = true;
  if (rest.size() > 2 || (rest.size() == 2 && (hexval(rest[1]) < 0 || hexval(rest[1]) > 8))) {
    why = "remote request length must be one digit 0..8";
    return false;
  }
  f.len = rest.size() == 2 ? static_cast<std::uint8_t>(hexval(rest[1])) : 0;
  return true;
}

// After "#": up to 8 data bytes, and the len8_dlc suffix "_9".."_F" of 8-byte frames.
bool parse_candump_classic(std::string_view rest, CanFrame& f, std::string& why) {
  std::string_view data = rest;
  const std::size_t us = rest.find('_');
  if (us != std::string_view::npos) {
    const std::string_view dlc = rest.substr(us + 1);
    if (dlc.size() != 1 || hexval(dlc[0]) < 9) {
      why = "bad DLC suffix '_" + std::string(dlc) + "' (9..F)";
      return false;
    }
    data = rest.substr(0, us);
  }
  if (!parse_data(data, kCanMaxLen, f, why)) return false;
  if (us != std::string_view::npos && f.len != 8) {
    why = "DLC suffix only follows 8 data bytes";
    return false;
  }
  return true;
}

}  // namespace

bool parse_candump_frame(std::string_view s, CanFrame& out, std::string& why) {
  const std::size_t hash = s.find('#');
  if (hash == std::string_view::npos) {
    why = "no '#' in frame '" + std::string(s) + "'";
    return false;
  }
  CanFrame f;
  if (!parse_candump_id(s.substr(0, hash), f, why)) return false;
  const std::string_view rest = s.substr(hash + 1);
  bool ok;
  if (!rest.empty() && rest[0] == '#')
    ok = parse_candump_fd(rest, f, why);
  else if (!rest.empty() && (rest[0] == 'R' || rest[0] == 'r'))
    ok = parse_candump_rtr(rest, f, why);
  else
    ok = parse_candump_classic(rest, f, why);
  if (!ok) return false;
  out = f;
  return true;
}

bool parse_candump_line(std::string_view line, LogRecord& out, std::string& why) {
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  if (line.empty() || line[0] != '(') {
    why = "expected '(' timestamp at the start";
    return false;
  }
  const std::size_t close = line.find(')');
  if (close == std::string_view::npos) {
    why = "timestamp not closed by ')'";
    return false;
  }
  const std::string_view ts = line.substr(1, close - 1);
  const std::size_t dot = ts.find('.');
  if (dot == std::string_view::npos || dot == 0 || ts.size() - dot - 1 != 6 || dot > 12) {
    why = "timestamp must be seconds.microseconds (6 digits): '" + std::string(ts) + "'";
    return false;
  }
  std::int64_t sec = 0, usec = 0;
  for (std::size_t i = 0; i < ts.size(); ++i) {
    if (i == dot) continue;
    if (ts[i] < '0' || ts[i] > '9') {
      why = "non-digit in timestamp '" + std::string(ts) + "'";
      return false;
    }
    (i < dot ? sec : usec) = (i < dot ? sec : usec) * 10 + (ts[i] - '0');
  }
  std::string_view rest = line.substr(close + 1);
  auto token = [&rest]() {
    std::size_t b = 0;
    while (b < rest.size() && (rest[b] == ' ' || rest[b] == '\t')) ++b;
    std::size_t e = b;
    while (e < rest.size() && rest[e] != ' ' && rest[e] != '\t') ++e;
    const std::string_view t = rest.substr(b, e - b);
    rest.remove_prefix(e);
    return t;
  };
  if (rest.empty() || (rest[0] != ' ' && rest[0] != '\t')) {
    why = "expected a space after the timestamp";
    return false;
  }
  const std::string_view iface = token();
  const std::string_view frame = token();
  const std::string_view dir = token();
  const std::string_view extra = token();
  if (iface.empty() || frame.empty()) {
    why = "expected '(time) interface frame'";
    return false;
  }
  if (!extra.empty() || (!dir.empty() && dir != "T" && dir != "R")) {
    why = "unexpected text after the frame: '" + std::string(dir) + "'";
    return false;
  }
  LogRecord r;
  r.time_us = sec * 1000000 + usec;
  r.interface = std::string(iface);
  if (!parse_candump_frame(frame, r.frame, why)) return false;
  out = std::move(r);
  return true;
}

LogReadResult read_candump(std::istream& in) {
  LogReadResult res;
  std::string line;
  while (std::getline(in, line)) {
    ++res.lines;
    const bool final_unterminated = in.eof();  // getline hit EOF before a newline
    std::string_view v = line;
    while (!v.empty() && (v.back() == '\r' || v.back() == ' ' || v.back() == '\t'))
      v.remove_suffix(1);
    if (v.empty()) continue;
    LogRecord r;
    std::string why;
    if (parse_candump_line(v, r, why)) {
      res.records.push_back(std::move(r));
    } else {
      std::string msg = "line " + std::to_string(res.lines) + ": ";
      if (final_unterminated) msg += "truncated final line (no newline): ";
      res.errors.push_back({res.lines, msg + why});
    }
  }
  return res;
}

LogReadResult read_candump_file(const std::string& path) {
  std::ifstream f(path);
  if (!f) {
    LogReadResult r;
    r.errors.push_back({0, path + ": cannot open"});
    return r;
  }
  LogReadResult r = read_candump(f);
  for (auto& e : r.errors) e.message = path + ":" + e.message.substr(5);  // "path:7: ..."
  return r;
}

CandumpWriter::CandumpWriter(std::ostream& out, std::size_t flush_every)
    : out_(out), flush_every_(flush_every == 0 ? 1 : flush_every) {}

CandumpWriter::~CandumpWriter() { out_.flush(); }

bool CandumpWriter::write(const LogRecord& r) {
  out_ << format_candump_line(r) << '\n';
  if (++lines_ % flush_every_ == 0) out_.flush();
  return static_cast<bool>(out_);
}

bool CandumpWriter::write(std::int64_t time_us, const std::string& iface, const CanFrame& f) {
  LogRecord r;
  r.time_us = time_us;
  r.interface = iface;
  r.frame = f;
  return write(r);
}

bool CandumpWriter::flush() {
  out_.flush();
  return static_cast<bool>(out_);
}

}  // namespace gyro::bus
