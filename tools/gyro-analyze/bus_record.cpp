#include "bus_record.hpp"

#include <algorithm>
#include <fstream>
#include <map>

#include "gyro/bus/candump.hpp"
#include "gyro/bus/codec.hpp"

namespace gyro::analyze {

bool looks_like_candump(const std::string& path) {
  std::ifstream f(path);
  std::string l;
  while (std::getline(f, l)) {
    const auto a = l.find_first_not_of(" \t\r");
    if (a == std::string::npos) continue;
    return l[a] == '(';
  }
  return false;
}

MeasuredRecord read_bus_log(const std::string& path, const bus::BusConfig& bc, const ElectrodeGeometry& el,
                            const RotationProfile& rotation, BusLogStats& st) {
  const bus::LogReadResult log = bus::read_candump_file(path);
  st.lines = log.lines;
  if (!log.ok()) {
    std::string msg = path + ":" + log.errors.front().message;
    if (log.errors.size() > 1) msg += " (and " + std::to_string(log.errors.size() - 1) + " more bad lines)";
    throw RecordError(msg);
  }
  const bus::FrameCodec codec(bc);
  struct Sample {
    std::uint64_t t_ns;
    std::uint16_t seq;
    Eigen::Vector2d q;
  };
  std::vector<Sample> samples;
  // The last drive answering each sample seq, in log order (a sample's seq recurs after
  // 65536 periods: drives are matched to the newest sample with that seq seen so far).
  std::map<std::size_t, ElectrodeVoltages> drive_for;  // index into samples -> voltages
  std::map<std::uint16_t, std::size_t> last_index_of_seq;
  for (const auto& rec : log.records) {
    bus::Message m;
    const bus::CodecStatus cs = codec.decode(rec.frame, m);
    if (cs != bus::CodecStatus::Ok) {
      const bool ours = rec.frame.id == bc.ids.sample || rec.frame.id == bc.ids.drive;
      (ours ? st.undecodable : st.other_frames)++;
      continue;
    }
    if (const auto* s = std::get_if<bus::CapacitanceSample>(&m)) {
      if (!samples.empty() && s->device_time_ns <= samples.back().t_ns) {
        ++st.duplicate_samples;  // a lockstep re-send, or out of order: keep the first
        continue;
      }
      std::array<double, 8> C;
      for (int k = 0; k < 8; ++k) C[k] = s->C_fF[k] * 1e-15;
      if (s->status != 0) ++st.flagged;
      samples.push_back({s->device_time_ns, s->seq, deflection_from_capacitances(el, C)});
      last_index_of_seq[s->seq] = samples.size() - 1;
    } else if (const auto* d = std::get_if<bus::DriveVoltages>(&m)) {
      ++st.drives;
      const auto it = last_index_of_seq.find(d->answers_seq);
      if (it == last_index_of_seq.end()) continue;
      ElectrodeVoltages V{};
      if (d->mode != bus::DriveMode::Safe)
        for (int k = 0; k < 4; ++k) {
          V.Vx[k] = d->V[k];
          V.Vy[k] = d->V[k + 4];
        }
      drive_for[it->second] = V;
    } else {
      ++st.other_frames;
    }
  }
  st.samples = samples.size();
  if (samples.empty())
    throw RecordError(path + ": no capacitance frames (ID 0x" + [&] {
      char b[16];
      std::snprintf(b, sizeof b, "%X", bc.ids.sample);
      return std::string(b);
    }() + ") in " + std::to_string(log.records.size()) + " frames: wrong [bus] configuration?");
  MeasuredRecord r;
  r.source = path;
  bool any_drive = false;
  ElectrodeVoltages held{};
  const double t0 = 0;  // device time as on the bus: K(t) drifts from device time 0
  std::uint64_t step_ns = 0;
  for (std::size_t k = 0; k < samples.size(); ++k) {
    const auto& s = samples[k];
    r.t_s.push_back(t0 + 1e-9 * static_cast<double>(s.t_ns));
    r.x_m.push_back(s.q.x());
    r.y_m.push_back(s.q.y());
    r.omega_rad_per_s.push_back(rotation.rate(r.t_s.back()));
    const auto it = drive_for.find(k);
    if (it != drive_for.end()) held = it->second;  // else: the latest one holds (realtime)
    for (int i = 0; i < 4; ++i) any_drive = any_drive || held.Vx[i] != 0 || held.Vy[i] != 0;
    r.V.push_back(held);
    if (k > 0) {
      const std::uint64_t dt = s.t_ns - samples[k - 1].t_ns;
      if (step_ns == 0 || dt < step_ns) step_ns = dt;
    }
  }
  if (step_ns > 0)
    for (std::size_t k = 1; k < samples.size(); ++k)
      st.gaps += (samples[k].t_ns - samples[k - 1].t_ns + step_ns / 2) / step_ns - 1;
  if (!any_drive) r.V.clear();
  bool any_rate = false;
  for (double w : r.omega_rad_per_s) any_rate = any_rate || w != 0;
  if (!any_rate) r.omega_rad_per_s.clear();
  return r;
}

}  // namespace gyro::analyze
