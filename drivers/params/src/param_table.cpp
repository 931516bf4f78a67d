#include "gyro/params/param_table.hpp"

#include <charconv>
#include <cmath>
#include <map>
#include <ostream>
#include <sstream>
#include <toml++/toml.h>

namespace gyro::params {

namespace {

// Shortest text that reads back to the same double, always a TOML float (so a printed
// default keeps its type): 200000 -> "200000.0".
std::string real_text(double v) {
  if (std::isnan(v)) return "nan";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  // Fixed notation where a human writes it (200000.0, 0.05), else scientific (1e-09).
  const double a = std::abs(v);
  const auto fmt = (a == 0 || (a >= 1e-4 && a < 1e7)) ? std::chars_format::fixed : std::chars_format::scientific;
  char buf[400];
  const auto r = std::to_chars(buf, buf + sizeof buf, v, fmt);
  std::string s(buf, r.ptr);
  if (s.find_first_of(".e") == std::string::npos) s += ".0";
  return s;
}

// Shortest round-trip text, as a human writes it (bounds: "0", "65535", "0.5").
std::string int_text(double v) {
  if (std::isnan(v)) return "nan";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  const double a = std::abs(v);
  const auto fmt = (a == 0 || (a >= 1e-4 && a < 1e16)) ? std::chars_format::fixed : std::chars_format::scientific;
  char buf[400];
  const auto r = std::to_chars(buf, buf + sizeof buf, v, fmt);
  return std::string(buf, r.ptr);
}

std::string quoted(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\';
    out += c;
  }
  return out + "\"";
}

std::string value_text(const Value& v) {
  switch (v.kind) {
    case Kind::Real: return real_text(v.real);
    case Kind::Integer: return std::to_string(v.integer);
    case Kind::Flag: return v.flag ? "true" : "false";
    case Kind::Text: return quoted(v.text);
    case Kind::IntegerList: {
      std::string s = "[";
      for (std::size_t k = 0; k < v.integers.size(); ++k) s += (k ? ", " : "") + std::to_string(v.integers[k]);
      return s + "]";
    }
    case Kind::Tables: return "";
  }
  return "";
}

std::string choices_text(const std::vector<std::string>& c) {
  std::string s;
  for (std::size_t k = 0; k < c.size(); ++k) {
    if (k) s += k + 1 == c.size() ? " or " : ", ";
    s += quoted(c[k]);
  }
  return s;
}

std::string integer_range(const Limits& l) {
  if (std::isinf(l.hi)) return ">= " + int_text(l.lo);
  return int_text(l.lo) + ".." + int_text(l.hi);
}

// What is wrong with a value of the right kind ("" when nothing).
std::string value_error(const Param& p, const Value& v) {
  switch (p.kind) {
    case Kind::Real:
      if (std::isnan(v.real)) return "is NaN";
      if (!p.limits.contains(v.real)) return "must be " + p.limits.text() + " (got " + int_text(v.real) + ")";
      break;
    case Kind::Integer:
      if (!p.limits.contains(static_cast<double>(v.integer)))
        return "must be an integer in " + integer_range(p.limits) + " (got " + std::to_string(v.integer) + ")";
      break;
    case Kind::Text:
      if (!p.choices.empty() && std::find(p.choices.begin(), p.choices.end(), v.text) == p.choices.end())
        return "must be " + choices_text(p.choices) + " (got " + quoted(v.text) + ")";
      break;
    case Kind::IntegerList: {
      // The parameter's own check speaks first: it knows what the list means.
      if (p.check) {
        const std::string why = p.check(v);
        if (!why.empty()) return why;
      }
      const std::size_t n = v.integers.size();
      if (n < p.min_items || n > p.max_items)
        return p.min_items == p.max_items ? "must have " + std::to_string(p.min_items) + " elements"
                                          : "must have at least " + std::to_string(p.min_items) + " elements";
      for (auto e : v.integers)
        if (!p.limits.contains(static_cast<double>(e)))
          return "elements must be integers in " + integer_range(p.limits) + " (got " + std::to_string(e) + ")";
      return "";
    }
    case Kind::Flag:
    case Kind::Tables: break;
  }
  return p.check ? p.check(v) : std::string();
}

// The node as a value of p's kind, or the error ("" on success).
std::string node_value(const Param& p, const toml::node& n, Value& v) {
  v.kind = p.kind;
  switch (p.kind) {
    case Kind::Real:
      if (n.is_integer()) v.real = static_cast<double>(n.as_integer()->get());
      else if (n.is_floating_point()) v.real = n.as_floating_point()->get();
      else return "must be a number";
      return "";
    case Kind::Integer:
      if (n.is_integer()) {
        v.integer = n.as_integer()->get();
        return "";
      }
      if (n.is_floating_point()) {
        // 1.0 is taken as 1; 1.5, nan or 1e300 are not integers (and no cast of them is UB).
        const double d = n.as_floating_point()->get();
        if (std::isfinite(d) && std::floor(d) == d && std::abs(d) <= 9007199254740992.0) {
          v.integer = static_cast<std::int64_t>(d);
          return "";
        }
        return "must be an integer in " + integer_range(p.limits) + " (got " + int_text(d) + ")";
      }
      return "must be an integer";
    case Kind::Flag:
      if (!n.is_boolean()) return "must be true or false";
      v.flag = n.as_boolean()->get();
      return "";
    case Kind::Text:
      if (!n.is_string()) return "must be a string";
      v.text = n.as_string()->get();
      return "";
    case Kind::IntegerList: {
      const toml::array* a = n.as_array();
      if (!a) return "must be an array";
      for (const auto& e : *a) {
        // is_integer() first: value<int64_t>() of a float such as 65e35 converts it (UB).
        if (!e.is_integer()) return "elements must be integers";
        v.integers.push_back(e.as_integer()->get());
      }
      return "";
    }
    case Kind::Tables: return "";
  }
  return "";
}

std::string line_of(const std::string& source, const toml::node& n) {
  return source + ":" + std::to_string(n.source().begin.line);
}

class FileCheck : public Check {
 public:
  FileCheck(std::string prefix, std::string source) : prefix_(std::move(prefix)), source_(std::move(source)) {}
  std::map<std::string, std::string> where;  // key -> "file:line" or "--set ARG"
  bool given(const std::string& key) const override { return where.count(key) != 0; }
  [[noreturn]] void fail(const std::string& key, const std::string& why) const override {
    const auto it = where.find(key);
    throw ConfigError((it != where.end() ? it->second : source_) + ": " + prefix_ + key + ": " + why);
  }

 private:
  std::string prefix_, source_;
};

// Code-built structs: the field's name is all there is to point at.
class CodeCheck : public Check {
 public:
  explicit CodeCheck(std::string prefix) : prefix_(std::move(prefix)) {}
  bool given(const std::string&) const override { return false; }
  [[noreturn]] void fail(const std::string& key, const std::string& why) const override {
    throw std::invalid_argument(prefix_ + key + ": " + why);
  }

 private:
  std::string prefix_;
};

std::set<std::string> read_table(const TableBase& t, void* s, const toml::table* node, const std::string& prefix,
                                 const std::string& source, const std::vector<const Override*>& overrides) {
  FileCheck check(prefix, source);
  auto store = [&](const Param& p, const Value& v, const std::string& key) {
    const std::string why = value_error(p, v);
    if (!why.empty()) check.fail(key, why);
    p.set(s, v);
  };
  if (node) {
    for (const auto& [k, n] : *node) {
      const std::string key(k.str());
      check.where[key] = line_of(source, n);
      const Param* p = t.find(key);
      if (!p) check.fail(key, "unknown key");
      if (p->kind == Kind::Tables) {
        const toml::array* a = n.as_array();
        if (!a || !a->is_array_of_tables())
          check.fail(key, "must be an array of tables [[" + prefix + key + "]]");
        p->clear(s);
        std::size_t i = 0;
        for (const auto& e : *a)
          read_table(*p->element, p->append(s), e.as_table(), prefix + key + "[" + std::to_string(i++) + "].", source, {});
        continue;
      }
      Value v;
      const std::string why = node_value(*p, n, v);
      if (!why.empty()) check.fail(key, why);
      store(*p, v, key);
    }
  }
  for (const Override* o : overrides) {
    check.where[o->key] = "--set " + o->arg;
    const Param* p = t.find(o->key);
    if (!p) check.fail(o->key, "unknown key");
    if (p->kind == Kind::Tables) check.fail(o->key, "an array of tables is set in the file, not with --set");
    Value v;
    v.kind = p->kind;
    const bool quoted_text = !o->value.empty() && (o->value[0] == '"' || o->value[0] == '\'');
    if (p->kind == Kind::Text && !quoted_text) {
      v.text = o->value;
    } else {
      toml::table one;
      try {
        one = toml::parse("v = " + o->value);
      } catch (const toml::parse_error& e) {
        check.fail(o->key, "not a TOML value (" + std::string(e.description()) + ")");
      }
      const std::string why = node_value(*p, *one.get("v"), v);
      if (!why.empty()) check.fail(o->key, why);
    }
    store(*p, v, o->key);
  }
  t.apply_rules(s, check);
  std::set<std::string> given;
  for (const auto& [k, w] : check.where) given.insert(k);
  return given;
}

void comment_lines(std::ostream& os, const std::string& indent, const std::string& text) {
  os << indent << "# " << text << "\n";
}

std::string describe(const Param& p) {
  std::string d;
  if (!p.unit.empty()) d += p.unit + "; ";
  d += p.limits_text() + ". " + p.meaning;
  return d;
}

void print_table_toml(std::ostream& os, const TableBase& t, const void* s, const std::string& name) {
  for (const Param& p : t.params()) {
    if (p.kind == Kind::Tables) continue;
    comment_lines(os, "", describe(p));
    os << (p.alternative ? "# " : "") << p.key << " = " << p.default_text(s) << "\n";
  }
  for (const Param& p : t.params()) {
    if (p.kind != Kind::Tables) continue;
    const std::string header = "[[" + name + "." + p.key + "]]";
    os << "\n# " << header << " " << p.meaning << " Any number, in this form:\n";
    os << "#   " << header << "\n";
    for (const Param& e : p.element->params())
      os << "#   " << e.key << " = " << e.default_text(p.element->defaults()) << "  # " << describe(e) << "\n";
    for (std::size_t i = 0; i < p.size(s); ++i) {
      os << header << "\n";
      print_table_toml(os, *p.element, p.at(s, i), name + "." + p.key);
    }
  }
}

std::string cell(std::string s) {
  std::string out;
  for (char c : s) out += c == '|' ? std::string("\\|") : std::string(1, c);
  return out;
}

void print_table_markdown(std::ostream& os, const TableBase& t, const std::string& prefix) {
  for (const Param& p : t.params()) {
    if (p.kind == Kind::Tables) {
      print_table_markdown(os, *p.element, prefix + p.key + "[].");
      continue;
    }
    os << "| `" << prefix << p.key << "` | `" << cell(p.default_text(t.defaults())) << "` | "
       << cell(p.unit.empty() ? "—" : p.unit) << " | " << cell(p.limits_text()) << " | " << cell(p.meaning) << " |\n";
  }
}

}  // namespace

bool Limits::contains(double v) const {
  if (std::isnan(v)) return false;
  if (std::isinf(v) && !infinite) return false;
  if (std::isinf(v) && infinite) return v > 0 ? std::isinf(hi) : std::isinf(lo);
  if (lo_open ? !(v > lo) : !(v >= lo)) return false;
  if (hi_open ? !(v < hi) : !(v <= hi)) return false;
  return true;
}

std::string Limits::text() const {
  std::string s;
  const bool has_lo = std::isfinite(lo), has_hi = std::isfinite(hi);
  if (has_lo && has_hi && (lo_open || hi_open))
    s = (lo_open ? "> " : ">= ") + int_text(lo) + " and " + (hi_open ? "< " : "<= ") + int_text(hi);
  else if (has_lo && has_hi) s = int_text(lo) + " .. " + int_text(hi);
  else if (has_lo) s = (lo_open ? "> " : ">= ") + int_text(lo);
  else if (has_hi) s = (hi_open ? "< " : "<= ") + int_text(hi);
  else s = infinite ? "any" : "finite";
  if (infinite && (has_lo || has_hi)) s += " or inf";
  return s;
}

std::string Param::limits_text() const {
  switch (kind) {
    case Kind::Real: return limits.text();
    case Kind::Integer: return "integer " + integer_range(limits);
    case Kind::Flag: return "true | false";
    case Kind::Text: return choices.empty() ? "text" : choices_text(choices);
    case Kind::IntegerList: {
      const std::string n = min_items == max_items ? std::to_string(min_items)
                                                   : std::to_string(min_items) + " or more";
      return n + " integers, each " + integer_range(limits);
    }
    case Kind::Tables: return "tables";
  }
  return "";
}

std::string Param::default_text(const void* s) const { return kind == Kind::Tables ? "" : value_text(get(s)); }

const Param* TableBase::find(const std::string& key) const {
  for (const Param& p : params_)
    if (p.key == key) return &p;
  return nullptr;
}

Param& TableBase::add(Param p) {
  params_.push_back(std::move(p));
  return params_.back();
}

void TableBase::apply_rules(const void* s, const Check& c) const {
  for (const auto& r : rules_) r(s, c);
}

void TableBase::validate_erased(const void* s, const std::string& prefix) const {
  CodeCheck check(prefix);
  for (const Param& p : params_) {
    if (p.kind == Kind::Tables) {
      for (std::size_t i = 0; i < p.size(s); ++i)
        p.element->validate_erased(p.at(s, i), prefix + p.key + "[" + std::to_string(i) + "].");
      continue;
    }
    const std::string why = value_error(p, p.get(s));
    if (!why.empty()) check.fail(p.key, why);
  }
  apply_rules(s, check);
}

Override parse_override(const std::string& arg) {
  const auto eq = arg.find('=');
  const auto dot = arg.find('.');
  if (eq == std::string::npos || dot == std::string::npos || dot > eq || dot == 0 || dot + 1 == eq)
    throw ConfigError("--set " + arg + ": expected table.key=value");
  Override o;
  o.table = arg.substr(0, dot);
  o.key = arg.substr(dot + 1, eq - dot - 1);
  o.value = arg.substr(eq + 1);
  o.arg = arg;
  if (o.key.find('.') != std::string::npos)
    throw ConfigError("--set " + arg + ": expected table.key=value (one level: " + o.table + "." + o.key + ")");
  if (o.value.empty()) throw ConfigError("--set " + arg + ": " + o.table + "." + o.key + ": no value");
  return o;
}

std::vector<Override> parse_overrides(const std::vector<std::string>& args) {
  std::vector<Override> out;
  for (const auto& a : args) out.push_back(parse_override(a));
  return out;
}

Document::Document() : root_(std::make_shared<toml::table>()), source_("(defaults)") {}

Document::Document(const std::string& text, std::string source, std::vector<Override> overrides)
    : root_(std::make_shared<toml::table>()), source_(std::move(source)), overrides_(std::move(overrides)) {
  parse_toml(text, source_, *root_);
}

Document Document::load(const std::string& path, std::vector<Override> overrides) {
  if (path.empty()) {
    Document d;
    d.overrides_ = std::move(overrides);
    return d;
  }
  return Document(read_config_file(path), path, std::move(overrides));
}

std::set<std::string> Document::read_erased(const TableBase& t, void* s) const {
  const toml::table* node = config_table(*root_, t.name(), source_);
  std::vector<const Override*> mine;
  for (const auto& o : overrides_)
    if (o.table == t.name()) mine.push_back(&o);
  return read_table(t, s, node, t.name() + ".", source_, mine);
}

void Document::check_tables(const std::set<std::string>& tables) const {
  for (const auto& [k, v] : *root_) {
    const std::string key(k.str());
    if (!tables.count(key)) throw ConfigError(line_of(source_, v) + ": " + key + ": unknown table or key");
  }
  for (const auto& o : overrides_)
    if (!tables.count(o.table)) throw ConfigError("--set " + o.arg + ": " + o.table + ": unknown table");
}

std::string Document::where(const std::string& table, const std::string& key) const {
  for (auto it = overrides_.rbegin(); it != overrides_.rend(); ++it)
    if (it->table == table && it->key == key) return "--set " + it->arg;
  if (const toml::table* t = config_table(*root_, table, source_))
    if (const toml::node* n = t->get(key)) return line_of(source_, *n);
  return source_;
}

void print_toml(std::ostream& os, const std::vector<const TableBase*>& tables, const std::string& title) {
  os << "# " << title << "\n"
     << "# Every key at its default; each comment gives the unit, the allowed values and the\n"
     << "# meaning.  Keys shown commented out are alternative forms of the keys above them.\n";
  for (const TableBase* t : tables) {
    os << "\n# [" << t->name() << "] " << t->meaning() << "\n[" << t->name() << "]\n";
    print_table_toml(os, *t, t->defaults(), t->name());
  }
}

void print_markdown(std::ostream& os, const std::vector<const TableBase*>& tables) {
  os << "| key | default | unit | allowed | meaning |\n|---|---|---|---|---|\n";
  for (const TableBase* t : tables) print_table_markdown(os, *t, t->name() + ".");
}

}  // namespace gyro::params
