#include "gyro/params/config_file.hpp"

#include <cmath>
#include <fstream>
#include <sstream>
#include <toml++/toml.h>

namespace gyro {

TableReader::TableReader(const toml::table& t, std::string prefix, std::string source)
    : t_(t), prefix_(std::move(prefix)), source_(std::move(source)) {}

TableReader::~TableReader() noexcept(false) {
  if (!finished_ && std::uncaught_exceptions() == 0) finish();
}

void TableReader::fail(const std::string& key, const std::string& why) const {
  std::ostringstream os;
  os << source_;
  if (const auto* node = t_.get(key)) os << ":" << node->source().begin.line;
  os << ": " << prefix_ << key << ": " << why;
  throw ConfigError(os.str());
}

bool TableReader::has(const std::string& key) const { return t_.contains(key); }

double TableReader::number(const std::string& key, double dflt) {
  seen_.insert(key);
  const auto* node = t_.get(key);
  if (!node) return dflt;
  if (auto v = node->value<double>()) {
    if (std::isnan(*v)) fail(key, "is NaN");
    return *v;
  }
  fail(key, "must be a number");
}

double TableReader::positive(const std::string& key, double dflt) {
  const double v = number(key, dflt);
  if (!(v > 0)) fail(key, "must be > 0 (got " + std::to_string(v) + ")");
  return v;
}

bool TableReader::flag(const std::string& key, bool dflt) {
  seen_.insert(key);
  const auto* node = t_.get(key);
  if (!node) return dflt;
  if (auto v = node->value<bool>()) return *v;
  fail(key, "must be true or false");
}

std::string TableReader::text(const std::string& key, const std::string& dflt) {
  seen_.insert(key);
  const auto* node = t_.get(key);
  if (!node) return dflt;
  if (auto v = node->value<std::string>()) return *v;
  fail(key, "must be a string");
}

void TableReader::finish() {
  finished_ = true;
  for (const auto& [k, v] : t_) {
    const std::string key(k.str());
    if (!seen_.count(key)) {
      std::ostringstream os;
      os << source_ << ":" << v.source().begin.line << ": " << prefix_ << key
         << ": unknown key";
      throw ConfigError(os.str());
    }
  }
}


std::string read_config_file(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw ConfigError(path + ": cannot open");
  std::ostringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

void parse_toml(const std::string& text, const std::string& source, toml::table& out) {
  try {
    out = toml::parse(text, source);
  } catch (const toml::parse_error& e) {
    std::ostringstream os;
    os << source << ":" << e.source().begin.line << ": " << e.description();
    throw ConfigError(os.str());
  }
}

const toml::table* config_table(const toml::table& root, const std::string& name,
                                const std::string& source) {
  const auto* n = root.get(name);
  if (!n) return nullptr;
  if (!n->is_table())
    throw ConfigError(source + ":" + std::to_string(n->source().begin.line) + ": " + name +
                      ": must be a table");
  return n->as_table();
}

}  // namespace gyro
