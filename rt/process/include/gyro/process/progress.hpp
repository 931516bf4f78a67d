// Machine-readable progress of a running process: a JSON-lines file, one object a line,
// written every so many periods from inside the loop and once more when the loop ends,
// so that a supervisor (gyro-hil soak) follows counters and rates while the run lasts
// without parsing log text.  The loop's side is real-time safe: the line is formatted
// into a fixed buffer (no allocation) and appended with one write(2) on a descriptor
// opened before the loop.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace gyro::process {

// One JSON object, built in place: {"key": value, ...}.  Keys are the caller's literals
// and are written as they are (they need no escaping); string values have quotes and
// backslashes escaped and control characters dropped.  Non-finite numbers are written as
// null (JSON has no NaN).  A line that does not fit the buffer is marked overflowed and
// never written.  Real-time safe.
class JsonLine {
 public:
  JsonLine& add(const char* key, std::uint64_t v);
  JsonLine& add(const char* key, std::int64_t v);
  JsonLine& add(const char* key, int v) { return add(key, static_cast<std::int64_t>(v)); }
  JsonLine& add(const char* key, double v);
  JsonLine& add(const char* key, bool v);
  JsonLine& add(const char* key, const char* v);
  // The text with the closing "}\n", NUL-terminated (size() without the NUL); nullptr
  // when it overflowed.
  const char* finish();
  std::size_t size() const { return n_; }
  bool overflowed() const { return overflow_; }
  void clear() { n_ = 0; overflow_ = false; closed_ = false; }

 private:
  void key(const char* k);
  void put(const char* s, std::size_t len);
  void putc(char c) { put(&c, 1); }
  static constexpr std::size_t kCap = 1024;
  char buf_[kCap];
  std::size_t n_ = 0;
  bool overflow_ = false;
  bool closed_ = false;
};

// The file the lines go to.  open() truncates it (a run's file holds that run only) and
// is not real-time safe; write() is one write(2) with O_APPEND, so a reader sees whole
// lines except, at worst, the one being written (readers skip a last line that does not
// parse).  No file (never opened): write() does nothing.
class ProgressFile {
 public:
  ProgressFile() = default;
  ProgressFile(const ProgressFile&) = delete;
  ProgressFile& operator=(const ProgressFile&) = delete;
  ~ProgressFile();
  bool open(const std::string& path, std::string& error);
  bool is_open() const { return fd_ >= 0; }
  // false when the line overflowed or the write failed (counted in write_errors()).
  bool write(JsonLine& line);
  std::uint64_t write_errors() const { return write_errors_; }

 private:
  int fd_ = -1;
  std::uint64_t write_errors_ = 0;
};

// When the next progress line is due, by a count (samples, periods): every `every`
// (0: never, only the final line).  Real-time safe.
class ProgressEvery {
 public:
  explicit ProgressEvery(std::uint64_t every) : every_(every), next_(every) {}
  bool due(std::uint64_t count) {
    if (every_ == 0 || count < next_) return false;
    next_ = (count / every_ + 1) * every_;
    return true;
  }

 private:
  std::uint64_t every_, next_;
};

}  // namespace gyro::process
