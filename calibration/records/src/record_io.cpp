#include "gyro/records/record_io.hpp"

#include <array>
#include <charconv>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <istream>
#include <ostream>
#include <sstream>
#include <string_view>

namespace gyro {

namespace {

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) s.remove_suffix(1);
  return s;
}

// A finite or non-finite double, or false when the cell is not a number at all.
bool parse_double(std::string_view s, double& v) {
  s = trim(s);
  if (s.empty()) return false;
  if (s.front() == '+') s.remove_prefix(1);
  const auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  return ec == std::errc() && p == s.data() + s.size();
}

std::vector<std::string_view> split(std::string_view line) {
  std::vector<std::string_view> cells;
  std::size_t start = 0;
  for (;;) {
    const std::size_t c = line.find(',', start);
    cells.push_back(trim(line.substr(start, c == std::string_view::npos ? std::string_view::npos : c - start)));
    if (c == std::string_view::npos) break;
    start = c + 1;
  }
  return cells;
}

constexpr std::array<const char*, 8> kVoltageColumns = {"vx1", "vx2", "vx3", "vx4",
                                                        "vy1", "vy2", "vy3", "vy4"};

}  // namespace

double MeasuredRecord::mean_rate_Hz() const {
  if (t_s.size() < 2) return 0.0;
  return static_cast<double>(t_s.size() - 1) / (t_s.back() - t_s.front());
}

double MeasuredRecord::meta_number(const std::string& key, double dflt) const {
  const auto it = metadata.find(key);
  if (it == metadata.end()) return dflt;
  double v = 0;
  if (!parse_double(it->second, v) || !std::isfinite(v))
    throw RecordError(source + ": metadata " + key + "=" + it->second + ": not a finite number");
  return v;
}

void MeasuredRecord::validate() const {
  const std::size_t n = t_s.size();
  if (x_m.size() != n || y_m.size() != n) throw RecordError(source + ": t, x and y differ in length");
  if (!omega_rad_per_s.empty() && omega_rad_per_s.size() != n)
    throw RecordError(source + ": omega differs in length from t");
  if (!V.empty() && V.size() != n) throw RecordError(source + ": voltages differ in length from t");
  for (std::size_t k = 0; k < n; ++k) {
    const auto where = [&] { return source + ": sample " + std::to_string(k) + ": "; };
    if (!std::isfinite(t_s[k]) || !std::isfinite(x_m[k]) || !std::isfinite(y_m[k]))
      throw RecordError(where() + "non-finite t, x or y");
    if (k > 0 && !(t_s[k] > t_s[k - 1])) throw RecordError(where() + "time does not increase");
    if (!omega_rad_per_s.empty() && !std::isfinite(omega_rad_per_s[k]))
      throw RecordError(where() + "non-finite omega");
    if (!V.empty())
      for (int i = 0; i < 4; ++i)
        if (!std::isfinite(V[k].Vx[i]) || !std::isfinite(V[k].Vy[i]))
          throw RecordError(where() + "non-finite voltage");
  }
}

namespace {

// One pass over a CSV record: `# key=value` metadata first, then a header row naming the
// columns, then data rows.  Every error names the source and the line.
class CsvReader {
 public:
  explicit CsvReader(const std::string& source) { r_.source = source; }

  void line(std::string_view l) {
    ++lineno_;
    if (l.empty()) return;
    if (l.front() == '#') return comment(trim(l.substr(1)));
    const auto cells = split(l);
    if (!header_) return header(cells);
    row(cells);
  }

  MeasuredRecord finish() {
    if (!header_) throw RecordError(r_.source + ": no header row (t,x,y,...) and no data");
    if (r_.t_s.empty())
      throw RecordError(r_.source + ":" + std::to_string(header_line_) + ": header but no data rows");
    return std::move(r_);
  }

 private:
  [[noreturn]] void fail(const std::string& what) const {
    throw RecordError(r_.source + ":" + std::to_string(lineno_) + ": " + what);
  }

  void comment(std::string_view body) {
    if (header_) fail("comment after the header row (comments go first)");
    const std::size_t eq = body.find('=');
    const std::string key(eq == std::string_view::npos ? std::string_view() : trim(body.substr(0, eq)));
    // key=value when the key is one word (free-text comments may contain '=' too).
    if (key.empty() || key.find_first_of(" \t") != std::string::npos) return;
    r_.metadata[key] = std::string(trim(body.substr(eq + 1)));
    if (key == "sample_rate_hz" || key == "sample_rate_Hz" || key == "mass_kg" || key == "nominal_stiffness_N_per_m") {
      double v = 0;
      if (!parse_double(r_.metadata[key], v) || !std::isfinite(v) || !(v > 0))
        fail("metadata " + key + ": '" + r_.metadata[key] + "' is not a positive number");
    }
  }

  template <class Cells>
  void header(const Cells& cells) {
    header_ = true;
    header_line_ = lineno_;
    ncols_ = cells.size();
    for (std::size_t c = 0; c < cells.size(); ++c) {
      const std::string name(cells[c]);
      int* slot = nullptr;
      // The unit-suffixed names are the same columns (tools/diag/capture.sh writes them).
      if (name == "t" || name == "t_s") slot = &it_;
      else if (name == "x" || name == "x_m") slot = &ix_;
      else if (name == "y" || name == "y_m") slot = &iy_;
      else if (name == "omega" || name == "omega_rad_per_s") slot = &iw_;
      for (std::size_t k = 0; k < kVoltageColumns.size(); ++k)
        if (name == kVoltageColumns[k]) slot = &iv_[k];
      if (!slot) {
        double dummy;
        if (parse_double(name, dummy)) fail("expected a header row (t,x,y,...), found numbers");
        r_.warnings.push_back("column '" + name + "' ignored");
        continue;
      }
      if (*slot >= 0) fail("column '" + name + "' appears twice");
      *slot = static_cast<int>(c);
    }
    for (const auto& [slot, name] : {std::pair{it_, "t"}, std::pair{ix_, "x"}, std::pair{iy_, "y"}})
      if (slot < 0) fail("missing required column '" + std::string(name) + "'");
    int nv = 0;
    for (int v : iv_) nv += v >= 0;
    if (nv != 0 && nv != 8) fail("give all eight voltage columns vx1..vx4, vy1..vy4 or none");
  }

  template <class Cells>
  void row(const Cells& cells) {
    if (cells.size() != ncols_)
      fail(std::to_string(cells.size()) + " cells, the header (line " + std::to_string(header_line_) +
           ") has " + std::to_string(ncols_));
    const auto cell = [&](int c, const char* name) {
      double v = 0;
      const std::string_view s = cells[static_cast<std::size_t>(c)];
      if (!parse_double(s, v)) fail("column '" + std::string(name) + "': '" + std::string(s) + "' is not a number");
      if (!std::isfinite(v)) fail("column '" + std::string(name) + "': " + std::string(s) + " is not finite");
      return v;
    };
    const double t = cell(it_, "t");
    if (!r_.t_s.empty() && !(t > r_.t_s.back())) {
      std::ostringstream os;
      os << std::setprecision(17) << "column 't': time " << t << " does not increase (previous " << r_.t_s.back() << ")";
      fail(os.str());
    }
    r_.t_s.push_back(t);
    r_.x_m.push_back(cell(ix_, "x"));
    r_.y_m.push_back(cell(iy_, "y"));
    if (iw_ >= 0) r_.omega_rad_per_s.push_back(cell(iw_, "omega"));
    if (iv_[0] >= 0) {
      ElectrodeVoltages V;
      for (int k = 0; k < 4; ++k) {
        V.Vx[k] = cell(iv_[k], kVoltageColumns[k]);
        V.Vy[k] = cell(iv_[k + 4], kVoltageColumns[k + 4]);
      }
      r_.V.push_back(V);
    }
  }

  MeasuredRecord r_;
  std::size_t lineno_ = 0, ncols_ = 0, header_line_ = 0;
  bool header_ = false;
  int it_ = -1, ix_ = -1, iy_ = -1, iw_ = -1;  // column of each quantity (-1: absent)
  std::array<int, 8> iv_{-1, -1, -1, -1, -1, -1, -1, -1};
};

}  // namespace

MeasuredRecord read_csv_record(std::istream& in, const std::string& source) {
  CsvReader reader(source);
  std::string line;
  while (std::getline(in, line)) reader.line(trim(line));
  if (in.bad()) throw RecordError(source + ": read error");
  return reader.finish();
}

MeasuredRecord read_csv_record_file(const std::string& path) {
  std::ifstream f(path);
  if (!f) throw RecordError(path + ": cannot open");
  return read_csv_record(f, path);
}

void write_csv_record(std::ostream& out, const MeasuredRecord& r) {
  for (const auto& [k, v] : r.metadata) out << "# " << k << "=" << v << "\n";
  out << "t,x,y";
  if (r.has_rate()) out << ",omega";
  if (r.driven())
    for (const char* c : kVoltageColumns) out << "," << c;
  out << "\n" << std::setprecision(17);
  for (std::size_t k = 0; k < r.size(); ++k) {
    out << r.t_s[k] << "," << r.x_m[k] << "," << r.y_m[k];
    if (r.has_rate()) out << "," << r.omega_rad_per_s[k];
    if (r.driven()) {
      for (double v : r.V[k].Vx) out << "," << v;
      for (double v : r.V[k].Vy) out << "," << v;
    }
    out << "\n";
  }
}

}  // namespace gyro
