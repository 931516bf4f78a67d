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

namespace {

struct Sample {
  std::uint64_t t_ns;
  std::uint16_t seq;
  Eigen::Vector2d q;
  std::size_t log_pos;  // index in the log, for matching drives
};
struct Drive {
  std::uint16_t answers;
  ElectrodeVoltages V;
  std::size_t log_pos;
};

// The log's samples (through the front end: capacitances -> deflection) and drives, in
// log order; everything else counted.
void decode_log(const bus::LogReadResult& log, const bus::BusConfig& bc, const ElectrodeGeometry& el,
                std::vector<Sample>& samples, std::vector<Drive>& drives, BusLogStats& st) {
  const bus::FrameCodec codec(bc);
  for (std::size_t i = 0; i < log.records.size(); ++i) {
    const auto& rec = log.records[i];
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
      samples.push_back({s->device_time_ns, s->seq, deflection_from_capacitances(el, C), i});
    } else if (const auto* d = std::get_if<bus::DriveVoltages>(&m)) {
      ++st.drives;
      Drive dv{d->answers_seq, ElectrodeVoltages{}, i};
      if (d->mode != bus::DriveMode::Safe)
        for (int k = 0; k < 4; ++k) {
          dv.V.Vx[k] = d->V[k];
          dv.V.Vy[k] = d->V[k + 4];
        }
      drives.push_back(dv);
    } else {
      ++st.other_frames;
    }
  }
}

// Each drive to the sample it answers.  A monitor's log is not causal across senders (the
// runner's answer can reach the monitor before the emulator's sample does), and the
// 16-bit counter recurs every 65536 periods: the sample with that counter nearest in the
// log is the one.  Sample index -> voltages (the last drive wins).
std::map<std::size_t, ElectrodeVoltages> match_drives(const std::vector<Sample>& samples,
                                                      const std::vector<Drive>& drives) {
  std::map<std::uint16_t, std::vector<std::size_t>> by_seq;  // seq -> sample indices, in order
  for (std::size_t k = 0; k < samples.size(); ++k) by_seq[samples[k].seq].push_back(k);
  std::map<std::size_t, ElectrodeVoltages> drive_for;
  for (const auto& dv : drives) {
    const auto it = by_seq.find(dv.answers);
    if (it == by_seq.end()) continue;
    const auto& cand = it->second;
    auto pos = std::lower_bound(cand.begin(), cand.end(), dv.log_pos,
                                [&](std::size_t k, std::size_t p) { return samples[k].log_pos < p; });
    std::size_t best = pos == cand.end() ? cand.back() : *pos;
    if (pos != cand.begin()) {
      const std::size_t prev = *std::prev(pos);
      const auto dist = [&](std::size_t k) {
        return samples[k].log_pos > dv.log_pos ? samples[k].log_pos - dv.log_pos : dv.log_pos - samples[k].log_pos;
      };
      if (dist(prev) <= dist(best)) best = prev;
    }
    drive_for[best] = dv.V;
  }
  return drive_for;
}

// The record: device time as on the bus (K(t) drifts from device time 0), the deflection,
// the configured rate, and the voltages in force at each sample (a sample no drive answered
// keeps the latest, as in realtime).  Sample gaps counted in periods.
MeasuredRecord build_record(const std::string& path, const std::vector<Sample>& samples,
                            const std::map<std::size_t, ElectrodeVoltages>& drive_for,
                            const RotationProfile& rotation, BusLogStats& st) {
  MeasuredRecord r;
  r.source = path;
  bool any_drive = false;
  ElectrodeVoltages held{};
  std::uint64_t step_ns = 0;
  for (std::size_t k = 0; k < samples.size(); ++k) {
    const auto& s = samples[k];
    r.t_s.push_back(1e-9 * static_cast<double>(s.t_ns));
    r.x_m.push_back(s.q.x());
    r.y_m.push_back(s.q.y());
    r.omega_rad_per_s.push_back(rotation.rate(r.t_s.back()));
    const auto it = drive_for.find(k);
    if (it != drive_for.end()) held = it->second;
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

}  // namespace

MeasuredRecord read_bus_log(const std::string& path, const bus::BusConfig& bc, const ElectrodeGeometry& el,
                            const RotationProfile& rotation, BusLogStats& st) {
  const bus::LogReadResult log = bus::read_candump_file(path);
  st.lines = log.lines;
  if (!log.ok()) {
    std::string msg = log.errors.front().message;  // names the file and line already
    if (log.errors.size() > 1) msg += " (and " + std::to_string(log.errors.size() - 1) + " more bad lines)";
    throw RecordError(msg);
  }
  std::vector<Sample> samples;
  std::vector<Drive> drives;
  decode_log(log, bc, el, samples, drives, st);
  const auto drive_for = match_drives(samples, drives);
  st.samples = samples.size();
  if (samples.empty()) {
    char id[16];
    std::snprintf(id, sizeof id, "%X", bc.ids.sample);
    throw RecordError(path + ": no capacitance frames (ID 0x" + id + ") in " +
                      std::to_string(log.records.size()) + " frames: wrong [bus] configuration?");
  }
  return build_record(path, samples, drive_for, rotation, st);
}

}  // namespace gyro::analyze
