// Configuration files (TOML): reading, parsing and table readers shared by every
// component's configuration.  Parsing is pure (text in, values out); every error is a
// gyro::ConfigError whose message names the file, the line where known, and the field.
#pragma once

#include <set>
#include <stdexcept>
#include <string>

namespace toml { inline namespace v3 { class table; } }

namespace gyro {

struct ConfigError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Shared by every component's configuration reader:
// the file's text (ConfigError "path: cannot open" when unreadable);
std::string read_config_file(const std::string& path);
// the parsed document (a syntax error is a ConfigError "source:line: what");
void parse_toml(const std::string& text, const std::string& source, toml::table& out);
// the top-level table `name`, nullptr when absent, ConfigError when it is not a table.
const toml::table* config_table(const toml::table& root, const std::string& name,
                                const std::string& source);

// Helpers for other components' tables (throw ConfigError naming source:line: field).
class TableReader {
 public:
  TableReader(const toml::table& t, std::string prefix, std::string source);
  ~TableReader() noexcept(false);  // checks for unknown keys unless finish() ran
  double number(const std::string& key, double dflt);
  double positive(const std::string& key, double dflt);
  bool flag(const std::string& key, bool dflt);
  std::string text(const std::string& key, const std::string& dflt);
  bool has(const std::string& key) const;
  void mark(const std::string& key) { seen_.insert(key); }  // read by other means
  void finish();  // throws on keys that were never read

 private:
  [[noreturn]] void fail(const std::string& key, const std::string& why) const;
  const toml::table& t_;
  std::string prefix_, source_;
  std::set<std::string> seen_;
  bool finished_ = false;
};

}  // namespace gyro
