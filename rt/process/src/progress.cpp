#include "gyro/process/progress.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <cstring>

namespace gyro::process {

void JsonLine::put(const char* s, std::size_t len) {
  if (overflow_ || n_ + len + 3 > kCap) {  // keep room for "}\n" and the NUL
    overflow_ = true;
    return;
  }
  std::memcpy(buf_ + n_, s, len);
  n_ += len;
}

void JsonLine::key(const char* k) {
  putc(n_ == 0 ? '{' : ',');
  putc('"');
  put(k, std::strlen(k));
  put("\":", 2);
}

JsonLine& JsonLine::add(const char* k, std::uint64_t v) {
  key(k);
  char t[24];
  put(t, static_cast<std::size_t>(std::snprintf(t, sizeof t, "%" PRIu64, v)));
  return *this;
}

JsonLine& JsonLine::add(const char* k, std::int64_t v) {
  key(k);
  char t[24];
  put(t, static_cast<std::size_t>(std::snprintf(t, sizeof t, "%" PRId64, v)));
  return *this;
}

JsonLine& JsonLine::add(const char* k, double v) {
  key(k);
  if (!std::isfinite(v)) {
    put("null", 4);
    return *this;
  }
  char t[32];
  put(t, static_cast<std::size_t>(std::snprintf(t, sizeof t, "%.9g", v)));
  return *this;
}

JsonLine& JsonLine::add(const char* k, bool v) {
  key(k);
  v ? put("true", 4) : put("false", 5);
  return *this;
}

JsonLine& JsonLine::add(const char* k, const char* v) {
  key(k);
  putc('"');
  for (const char* p = v; *p; ++p) {
    const unsigned char c = static_cast<unsigned char>(*p);
    if (c < 0x20) continue;
    if (c == '"' || c == '\\') putc('\\');
    putc(static_cast<char>(c));
  }
  putc('"');
  return *this;
}

const char* JsonLine::finish() {
  if (overflow_) return nullptr;
  if (!closed_) {
    if (n_ == 0) buf_[n_++] = '{';
    buf_[n_++] = '}';  // room kept by put()
    buf_[n_++] = '\n';
    buf_[n_] = '\0';  // a C string too; size() leaves it out
    closed_ = true;
  }
  return buf_;
}

ProgressFile::~ProgressFile() {
  if (fd_ >= 0) ::close(fd_);
}

bool ProgressFile::open(const std::string& path, std::string& error) {
  if (fd_ >= 0) ::close(fd_);
  fd_ = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_APPEND | O_CLOEXEC, 0644);
  if (fd_ < 0) {
    error = path + ": cannot write: " + std::strerror(errno);
    return false;
  }
  return true;
}

bool ProgressFile::write(JsonLine& line) {
  if (fd_ < 0) return true;
  const char* text = line.finish();
  if (!text) {
    ++write_errors_;
    return false;
  }
  const ssize_t n = ::write(fd_, text, line.size());
  if (n != static_cast<ssize_t>(line.size())) {
    ++write_errors_;
    return false;
  }
  return true;
}

}  // namespace gyro::process
