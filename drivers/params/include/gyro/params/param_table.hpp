// Parameter tables: each component declares its configuration parameters once (key,
// default, unit, allowed range or strings, one line of meaning), bound to the fields of its
// struct.  Everything else is derived from that one declaration, so the reader, the
// validation, `--print-config`, the README's table and `--set` overrides cannot disagree:
//   - Document::read: the TOML reader (errors "file:line: table.key: what", unknown keys
//     refused) with `--set table.key=value` overrides applied on top, typed and checked by
//     the same table;
//   - Table::validate: the same ranges and rules on a struct built in code
//     (std::invalid_argument naming "table.key");
//   - print_toml / print_markdown: a complete, commented configuration file whose parsing
//     gives the defaults, and the parameter table of the README.
//
// Declaring a table (defaults come from a default-constructed S):
//   Table<Loop> t("loop", "timing shared by the runner and the emulator");
//   t.real("control_rate_Hz", &Loop::control_rate_Hz, "Hz", positive(), "periods per device second");
//   t.text("mode", &Loop::mode, {"lockstep", "realtime"}, "how the loop is paced");
//   t.rule([](const Loop& l, const Check& c) { if (...) c.fail("time_scale", "why"); });
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>
#include <functional>
#include <iosfwd>
#include <limits>
#include <memory>
#include <set>
#include <stdexcept>
#include <string>
#include <tuple>
#include <type_traits>
#include <vector>

#include "gyro/params/config_file.hpp"

namespace toml { inline namespace v3 { class table; } }

namespace gyro::params {

enum class Kind { Real, Integer, Flag, Text, IntegerList, Tables };

// A parameter's value, as read from a file or an override, before it is stored.
struct Value {
  Kind kind = Kind::Real;
  double real = 0;
  std::int64_t integer = 0;
  bool flag = false;
  std::string text;
  std::vector<std::int64_t> integers;
};

// Allowed numeric range (Real, Integer, and each element of an IntegerList).  NaN is never
// allowed; +-inf only with `infinite`.
struct Limits {
  double lo = -std::numeric_limits<double>::infinity();
  double hi = std::numeric_limits<double>::infinity();
  bool lo_open = false, hi_open = false;
  bool infinite = false;
  bool contains(double v) const;
  std::string text() const;  // "> 0", ">= 0", "0 .. 7", "any", "> 0 or inf"
};
inline Limits any() { return {}; }
inline Limits positive() { return {0, std::numeric_limits<double>::infinity(), true, false, false}; }
inline Limits nonneg() { return {0, std::numeric_limits<double>::infinity(), false, false, false}; }
inline Limits between(double lo, double hi) { return {lo, hi, false, false, false}; }
// (0, hi]: a rate or size that must be positive and that later code turns into a count.
inline Limits positive_at_most(double hi) { return {0, hi, true, false, false}; }
inline Limits positive_or_inf() {
  Limits l = positive();
  l.infinite = true;
  return l;
}

class TableBase;

// Type-erased parameter: Table<S> fills the accessors from a member pointer or a lambda.
struct Param {
  std::string key, unit, meaning;
  Kind kind = Kind::Real;
  Limits limits;
  std::vector<std::string> choices;  // Text: the allowed strings (empty: any string)
  std::size_t min_items = 0, max_items = std::numeric_limits<std::size_t>::max();
  // Printed commented out: an alternative form of other keys (e.g. h_N_per_m for h_rel), so
  // the printed file stays valid and parses to the defaults.
  bool alternative = false;
  std::function<Value(const void*)> get;
  std::function<void(void*, const Value&)> set;
  std::function<std::string(const Value&)> check;  // beyond kind and limits; "" = fine
  // Tables ([[table.key]]): the element's table and the vector's accessors.
  const TableBase* element = nullptr;
  std::function<void(void*)> clear;
  std::function<void*(void*)> append;
  std::function<std::size_t(const void*)> size;
  std::function<const void*(const void*, std::size_t)> at;

  std::string limits_text() const;    // the "allowed" column
  std::string default_text(const void* s) const;  // TOML text of the value in s
};

// Given to rules: whether a key was given (file or --set), and failure naming the key
// with its location (file:line, the --set argument, or the field name for a struct
// built in code).
class Check {
 public:
  virtual ~Check() = default;
  virtual bool given(const std::string& key) const = 0;
  [[noreturn]] virtual void fail(const std::string& key, const std::string& why) const = 0;
};

class TableBase {
 public:
  TableBase(std::string name, std::string meaning) : name_(std::move(name)), meaning_(std::move(meaning)) {}
  virtual ~TableBase() = default;
  const std::string& name() const { return name_; }
  const std::string& meaning() const { return meaning_; }
  const std::vector<Param>& params() const { return params_; }
  const Param* find(const std::string& key) const;
  virtual const void* defaults() const = 0;
  // Limits, choices and checks of every field, then the rules; throws
  // std::invalid_argument "prefix.key: why".
  void validate_erased(const void* s, const std::string& prefix) const;
  void apply_rules(const void* s, const Check& c) const;

 protected:
  Param& add(Param p);
  std::vector<std::function<void(const void*, const Check&)>> rules_;

 private:
  std::string name_, meaning_;
  std::vector<Param> params_;
};

template <class S>
class Table : public TableBase {
 public:
  Table(std::string name, std::string meaning) : TableBase(std::move(name), std::move(meaning)) {}
  const void* defaults() const override { return &defaults_; }
  const S& default_value() const { return defaults_; }

  // Fields by member pointer, or by an accessor `[](S& s) -> T& { return s.a.b; }`.
  template <class F>
  Param& real(const std::string& key, F field, const std::string& unit, Limits lim, const std::string& meaning) {
    Param p = base(key, Kind::Real, unit, meaning);
    p.limits = lim;
    auto acc = accessor<double>(field);
    p.get = [acc](const void* s) { Value v; v.kind = Kind::Real; v.real = acc(*mut(s)); return v; };
    p.set = [acc](void* s, const Value& v) { acc(*static_cast<S*>(s)) = v.real; };
    return add(std::move(p));
  }
  template <class T, class F>
  Param& integer(const std::string& key, F field, const std::string& unit, Limits lim, const std::string& meaning) {
    static_assert(std::is_integral_v<T>);
    Param p = base(key, Kind::Integer, unit, meaning);
    // The limits must keep the value inside T: the store below is a plain conversion.
    p.limits = lim;
    p.limits.lo = std::max<double>(p.limits.lo, static_cast<double>(std::numeric_limits<T>::min()));
    p.limits.hi = std::min<double>(p.limits.hi, std::min(static_cast<double>(std::numeric_limits<T>::max()), 9007199254740992.0));
    auto acc = accessor<T>(field);
    p.get = [acc](const void* s) { Value v; v.kind = Kind::Integer; v.integer = static_cast<std::int64_t>(acc(*mut(s))); return v; };
    p.set = [acc](void* s, const Value& v) { acc(*static_cast<S*>(s)) = static_cast<T>(v.integer); };
    return add(std::move(p));
  }
  template <class F>
  Param& flag(const std::string& key, F field, const std::string& meaning) {
    Param p = base(key, Kind::Flag, "", meaning);
    auto acc = accessor<bool>(field);
    p.get = [acc](const void* s) { Value v; v.kind = Kind::Flag; v.flag = acc(*mut(s)); return v; };
    p.set = [acc](void* s, const Value& v) { acc(*static_cast<S*>(s)) = v.flag; };
    return add(std::move(p));
  }
  // A string; `choices` non-empty: one of them (an enum spelled as in the file).
  template <class F>
  Param& text(const std::string& key, F field, std::vector<std::string> choices, const std::string& meaning) {
    Param p = base(key, Kind::Text, "", meaning);
    p.choices = std::move(choices);
    auto acc = accessor<std::string>(field);
    p.get = [acc](const void* s) { Value v; v.kind = Kind::Text; v.text = acc(*mut(s)); return v; };
    p.set = [acc](void* s, const Value& v) { acc(*static_cast<S*>(s)) = v.text; };
    return add(std::move(p));
  }
  // An array of integers in `element_limits`, stored in a container of T (std::vector or
  // std::array: a std::array takes exactly its size).
  template <class C, class F>
  Param& integers(const std::string& key, F field, const std::string& unit, Limits element_limits,
                  const std::string& meaning) {
    Param p = base(key, Kind::IntegerList, unit, meaning);
    p.limits = element_limits;
    auto acc = accessor<C>(field);
    if constexpr (!is_vector<C>::value) p.min_items = p.max_items = std::tuple_size<C>::value;
    p.get = [acc](const void* s) {
      Value v;
      v.kind = Kind::IntegerList;
      for (auto e : acc(*mut(s))) v.integers.push_back(static_cast<std::int64_t>(e));
      return v;
    };
    p.set = [acc](void* s, const Value& v) {
      C& c = acc(*static_cast<S*>(s));
      using E = typename C::value_type;
      if constexpr (is_vector<C>::value) {
        c.clear();
        for (auto e : v.integers) c.push_back(static_cast<E>(e));
      } else {
        for (std::size_t k = 0; k < c.size() && k < v.integers.size(); ++k) c[k] = static_cast<E>(v.integers[k]);
      }
    };
    return add(std::move(p));
  }
  // [[name.key]]: an array of tables, each element read by `element` into a std::vector<E>.
  template <class E>
  Param& tables(const std::string& key, std::vector<E> S::*field, const Table<E>& element, const std::string& meaning) {
    Param p = base(key, Kind::Tables, "", meaning);
    p.element = &element;
    p.clear = [field](void* s) { (static_cast<S*>(s)->*field).clear(); };
    p.append = [field](void* s) -> void* { auto& v = static_cast<S*>(s)->*field; v.emplace_back(); return &v.back(); };
    p.size = [field](const void* s) { return (static_cast<const S*>(s)->*field).size(); };
    p.at = [field](const void* s, std::size_t i) -> const void* { return &(static_cast<const S*>(s)->*field)[i]; };
    return add(std::move(p));
  }
  // A rule across fields, run after reading and by validate().
  void rule(std::function<void(const S&, const Check&)> r) {
    rules_.push_back([r](const void* s, const Check& c) { r(*static_cast<const S*>(s), c); });
  }
  // Throws std::invalid_argument naming "table.key" when s is outside the table.
  void validate(const S& s) const { validate_erased(&s, name() + "."); }

 private:
  template <class T> struct is_vector : std::false_type {};
  template <class T, class A> struct is_vector<std::vector<T, A>> : std::true_type {};
  static S* mut(const void* s) { return const_cast<S*>(static_cast<const S*>(s)); }
  template <class T, class F>
  static std::function<T&(S&)> accessor(F f) {
    if constexpr (std::is_member_object_pointer_v<F>) return [f](S& s) -> T& { return s.*f; };
    else return [f](S& s) -> T& { return f(s); };
  }
  static Param base(const std::string& key, Kind k, const std::string& unit, const std::string& meaning) {
    Param p;
    p.key = key;
    p.kind = k;
    p.unit = unit;
    p.meaning = meaning;
    return p;
  }
  S defaults_{};
};

// `--set table.key=value`.  The value is TOML (1e-3, true, [1, 2], "text"); a string
// parameter also takes bare text (--set bus.transport=socketcan).
struct Override {
  std::string table, key, value;
  std::string arg;  // as given, for messages
};
// Throws ConfigError "--set ARG: ..." when ARG is not table.key=value.
Override parse_override(const std::string& arg);
std::vector<Override> parse_overrides(const std::vector<std::string>& args);

// One configuration document: a TOML file (or none) plus overrides.
class Document {
 public:
  Document();  // no file: every table at its defaults (overrides still apply)
  Document(const std::string& text, std::string source, std::vector<Override> overrides = {});
  // path empty: no file.  Throws ConfigError "path: cannot open".
  static Document load(const std::string& path, std::vector<Override> overrides = {});
  const std::string& source() const { return source_; }
  const toml::table& root() const { return *root_; }
  const std::vector<Override>& overrides() const { return overrides_; }

  // Reads [t.name()] and its overrides into s (keys not given keep the value s has).
  // Returns the keys given.  Throws ConfigError naming file:line (or the --set argument),
  // table.key and what is wrong.
  template <class S>
  std::set<std::string> read(const Table<S>& t, S& s) const { return read_erased(t, &s); }
  // Refuses top-level keys and overrides of tables not in `tables` (those this process
  // reads and those it leaves to other processes).
  void check_tables(const std::set<std::string>& tables) const;
  // Where table.key was given: "--set ARG", "file:line", or the source when it was not.
  // For errors of rules across tables (emulator.node against bus.udp_ports).
  std::string where(const std::string& table, const std::string& key) const;

 private:
  std::set<std::string> read_erased(const TableBase& t, void* s) const;
  std::shared_ptr<toml::table> root_;
  std::string source_;
  std::vector<Override> overrides_;
};

// A complete configuration file: every table's keys with their defaults, each preceded
// by a comment with its meaning, unit and range.  Parsing it gives the defaults.
void print_toml(std::ostream& os, const std::vector<const TableBase*>& tables, const std::string& title);
// The README's parameter table (markdown).
void print_markdown(std::ostream& os, const std::vector<const TableBase*>& tables);

}  // namespace gyro::params
