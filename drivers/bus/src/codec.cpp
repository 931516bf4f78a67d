#include "gyro/bus/codec.hpp"

#include <bit>
#include <cmath>
#include <cstring>
#include <limits>

namespace gyro::bus {

static_assert(std::numeric_limits<float>::is_iec559, "float32 must be IEEE 754");

std::string_view to_string(CodecStatus s) {
  switch (s) {
    case CodecStatus::Ok: return "Ok";
    case CodecStatus::UnknownId: return "UnknownId";
    case CodecStatus::WrongLength: return "WrongLength";
    case CodecStatus::BadCheck: return "BadCheck";
    case CodecStatus::NonFinite: return "NonFinite";
    case CodecStatus::OutOfRange: return "OutOfRange";
    case CodecStatus::ErrorFrame: return "ErrorFrame";
  }
  return "?";
}

std::string_view to_string(RunState s) {
  switch (s) {
    case RunState::Idle: return "IDLE";
    case RunState::Calibrate: return "CALIBRATE";
    case RunState::Trim: return "TRIM";
    case RunState::Operate: return "OPERATE";
    case RunState::Fault: return "FAULT";
  }
  return "?";
}

std::string_view to_string(CommandCode c) {
  switch (c) {
    case CommandCode::StartCalibration: return "start_calibration";
    case CommandCode::Operate: return "operate";
    case CommandCode::Rearm: return "rearm";
    case CommandCode::Stop: return "stop";
    case CommandCode::SetRotationProfile: return "set_rotation_profile";
    case CommandCode::AddPerturbation: return "add_perturbation";
    case CommandCode::InjectFault: return "inject_fault";
  }
  return "?";
}

std::string_view to_string(FeCommandCode c) {
  switch (c) {
    case FeCommandCode::SetMode: return "set_mode";
    case FeCommandCode::SetEnergyLoop: return "set_energy_loop";
    case FeCommandCode::SetQuadLoop: return "set_quad_loop";
    case FeCommandCode::SetPll: return "set_pll";
    case FeCommandCode::SetCaptureTiming: return "set_capture_timing";
    case FeCommandCode::StartCapture: return "start_capture";
    case FeCommandCode::RequestBlocks: return "request_blocks";
  }
  return "?";
}

std::string_view to_string(FeMode m) {
  switch (m) {
    case FeMode::Safe: return "safe";
    case FeMode::Hold: return "hold";
    case FeMode::Run: return "run";
    case FeMode::Capture: return "capture";
  }
  return "?";
}

std::string_view to_string(CapturePhase p) {
  switch (p) {
    case CapturePhase::Idle: return "idle";
    case CapturePhase::Settle: return "settle";
    case CapturePhase::Ramp: return "ramp";
    case CapturePhase::Hold: return "hold";
    case CapturePhase::Record: return "record";
    case CapturePhase::Transfer: return "transfer";
  }
  return "?";
}

AveragedVariables averaged_variables(const FeTelemetry& t) {
  const double cx = t.Cx_m, sx = t.Sx_m, cy = t.Cy_m, sy = t.Sy_m;
  AveragedVariables v;
  v.E = cx * cx + sx * sx + cy * cy + sy * sy;
  v.Q = 2 * (cx * sy - cy * sx);
  v.R = cx * cx + sx * sx - cy * cy - sy * sy;
  v.S = 2 * (cx * cy + sx * sy);
  v.L = 2 * (cx * sx + cy * sy);
  v.theta_rad = 0.5 * std::atan2(v.S, v.R);
  return v;
}

namespace {

constexpr std::array<std::uint16_t, 256> make_crc_table() {
  std::array<std::uint16_t, 256> t{};
  for (unsigned i = 0; i < 256; ++i) {
    std::uint16_t c = static_cast<std::uint16_t>(i << 8);
    for (int b = 0; b < 8; ++b)
      c = static_cast<std::uint16_t>((c & 0x8000) ? (c << 1) ^ 0x1021 : (c << 1));
    t[i] = c;
  }
  return t;
}
constexpr auto kCrcTable = make_crc_table();

// Little-endian field access within a frame's data (offsets are compile-time layouts
// checked against the frame length before use).
struct Writer {
  std::uint8_t* p;
  void u8(std::size_t o, std::uint8_t v) { p[o] = v; }
  void u16(std::size_t o, std::uint16_t v) {
    p[o] = static_cast<std::uint8_t>(v);
    p[o + 1] = static_cast<std::uint8_t>(v >> 8);
  }
  void u32(std::size_t o, std::uint32_t v) {
    for (int i = 0; i < 4; ++i) p[o + i] = static_cast<std::uint8_t>(v >> (8 * i));
  }
  void u64(std::size_t o, std::uint64_t v) {
    for (int i = 0; i < 8; ++i) p[o + i] = static_cast<std::uint8_t>(v >> (8 * i));
  }
  void i32(std::size_t o, std::int32_t v) { u32(o, static_cast<std::uint32_t>(v)); }
  void f32(std::size_t o, float v) { u32(o, std::bit_cast<std::uint32_t>(v)); }
};

struct Reader {
  const std::uint8_t* p;
  std::uint8_t u8(std::size_t o) const { return p[o]; }
  std::uint16_t u16(std::size_t o) const {
    return static_cast<std::uint16_t>(p[o] | (p[o + 1] << 8));
  }
  std::uint32_t u32(std::size_t o) const {
    std::uint32_t v = 0;
    for (int i = 3; i >= 0; --i) v = (v << 8) | p[o + i];
    return v;
  }
  std::uint64_t u64(std::size_t o) const {
    std::uint64_t v = 0;
    for (int i = 7; i >= 0; --i) v = (v << 8) | p[o + i];
    return v;
  }
  std::int32_t i32(std::size_t o) const { return static_cast<std::int32_t>(u32(o)); }
  float f32(std::size_t o) const { return std::bit_cast<float>(u32(o)); }
};

// double -> float32, refusing what does not survive as a finite float.
bool to_f32(double v, float& out) {
  if (!std::isfinite(v)) return false;
  out = static_cast<float>(v);
  return std::isfinite(out);
}

// value -> int32 counts, refusing what saturates.
bool to_counts(double v, double lsb, double offset, std::int32_t& out) {
  const double r = std::nearbyint((v - offset) / lsb);
  if (!(r >= std::numeric_limits<std::int32_t>::min() &&
        r <= std::numeric_limits<std::int32_t>::max()))
    return false;
  out = static_cast<std::int32_t>(r);
  return true;
}

bool all_finite(std::span<const double> v) {
  for (double x : v)
    if (!std::isfinite(x)) return false;
  return true;
}

}  // namespace

std::uint16_t crc16_ccitt(std::span<const std::uint8_t> bytes, std::uint16_t crc) {
  for (std::uint8_t b : bytes)
    crc = static_cast<std::uint16_t>((crc << 8) ^ kCrcTable[((crc >> 8) ^ b) & 0xFF]);
  return crc;
}

void seal(CanFrame& f) {
  if (f.len < 2) return;
  const std::uint16_t c = crc16_ccitt({f.data.data(), static_cast<std::size_t>(f.len - 2)});
  Writer{f.data.data()}.u16(f.len - 2, c);
}

FrameCodec::FrameCodec(BusConfig cfg) : cfg_(std::move(cfg)) {}

FrameKind FrameCodec::kind(const CanFrame& f) const {
  if (f.error || f.extended != cfg_.extended_ids) return FrameKind::None;
  const FrameIds& i = cfg_.ids;
  if (f.id == i.sample) return FrameKind::Sample;
  if (f.id == i.drive) return FrameKind::Drive;
  if (f.id == i.status) return FrameKind::Status;
  if (f.id == i.params) return FrameKind::Params;
  if (f.id == i.angle) return FrameKind::Angle;
  if (f.id == i.command) return FrameKind::Command;
  if (f.id == i.fe_command) return FrameKind::FeCommand;
  if (f.id == i.telemetry) return FrameKind::Telemetry;
  if (f.id == i.dc) return FrameKind::DcVoltages;
  if (f.id == i.angle_rate) return FrameKind::AngleRate;
  if (f.id == i.truth) return FrameKind::Truth;
  return FrameKind::None;
}

CodecStatus FrameCodec::check(const CanFrame& f, FrameKind want, std::uint8_t len) const {
  if (f.error) return CodecStatus::ErrorFrame;
  if (kind(f) != want) return CodecStatus::UnknownId;
  if (!f.fd || f.rtr || f.len != len) return CodecStatus::WrongLength;
  Reader r{f.data.data()};
  if (crc16_ccitt({f.data.data(), static_cast<std::size_t>(len - 2)}) != r.u16(len - 2))
    return CodecStatus::BadCheck;
  return CodecStatus::Ok;
}

CanFrame FrameCodec::blank(std::uint32_t id, std::uint8_t len) const {
  CanFrame f;
  f.id = id;
  f.extended = cfg_.extended_ids;
  f.fd = true;
  f.brs = cfg_.brs;
  f.len = len;
  return f;
}

// --- CapacitanceSample ---------------------------------------------------------------

CodecStatus FrameCodec::encode(const CapacitanceSample& m, CanFrame& out) const {
  if (!all_finite(m.C_fF)) return CodecStatus::NonFinite;
  CanFrame f = blank(cfg_.ids.sample, kSampleLen);
  Writer w{f.data.data()};
  w.u16(0, m.seq);
  w.u64(2, m.device_time_ns);
  w.u16(10, m.status);
  for (std::size_t k = 0; k < 8; ++k) {
    std::int32_t raw;
    if (!to_counts(m.C_fF[cfg_.sense_map[k]], cfg_.capacitance_lsb_fF,
                   cfg_.capacitance_offset_fF, raw))
      return CodecStatus::OutOfRange;
    w.i32(12 + 4 * k, raw);
  }
  seal(f);
  out = f;
  return CodecStatus::Ok;
}

CodecStatus FrameCodec::decode(const CanFrame& f, CapacitanceSample& out) const {
  if (auto s = check(f, FrameKind::Sample, kSampleLen); s != CodecStatus::Ok) return s;
  Reader r{f.data.data()};
  CapacitanceSample m;
  m.seq = r.u16(0);
  m.device_time_ns = r.u64(2);
  m.status = r.u16(10);
  for (std::size_t k = 0; k < 8; ++k)
    m.C_fF[cfg_.sense_map[k]] =
        r.i32(12 + 4 * k) * cfg_.capacitance_lsb_fF + cfg_.capacitance_offset_fF;
  out = m;
  return CodecStatus::Ok;
}

// --- the eight voltages (DriveVoltages, DcVoltages) --------------------------------------

CodecStatus FrameCodec::put_voltages(const std::array<double, 8>& V, std::uint8_t* data) const {
  Writer w{data};
  for (std::size_t k = 0; k < 8; ++k) {
    const double v = V[cfg_.drive_map[k]];
    std::int32_t raw;
    if (std::abs(v) > cfg_.voltage_limit_V || !to_counts(v, cfg_.voltage_lsb_V, 0.0, raw))
      return CodecStatus::OutOfRange;
    w.i32(8 + 4 * k, raw);
  }
  return CodecStatus::Ok;
}

CodecStatus FrameCodec::get_voltages(const std::uint8_t* data, std::array<double, 8>& V) const {
  Reader r{data};
  for (std::size_t k = 0; k < 8; ++k) {
    const double v = r.i32(8 + 4 * k) * cfg_.voltage_lsb_V;
    // half an LSB of slack so that a value encoded at the limit decodes
    if (std::abs(v) > cfg_.voltage_limit_V + 0.5 * cfg_.voltage_lsb_V)
      return CodecStatus::OutOfRange;
    V[cfg_.drive_map[k]] = v;
  }
  return CodecStatus::Ok;
}

// --- DriveVoltages -------------------------------------------------------------------

CodecStatus FrameCodec::encode(const DriveVoltages& m, CanFrame& out) const {
  if (!all_finite(m.V)) return CodecStatus::NonFinite;
  if (static_cast<std::uint8_t>(m.mode) >= kDriveModeCount) return CodecStatus::OutOfRange;
  CanFrame f = blank(cfg_.ids.drive, kDriveLen);
  Writer w{f.data.data()};
  w.u16(0, m.seq);
  w.u16(2, m.answers_seq);
  w.u8(4, static_cast<std::uint8_t>(m.mode));
  if (auto s = put_voltages(m.V, f.data.data()); s != CodecStatus::Ok) return s;
  seal(f);
  out = f;
  return CodecStatus::Ok;
}

CodecStatus FrameCodec::decode(const CanFrame& f, DriveVoltages& out) const {
  if (auto s = check(f, FrameKind::Drive, kDriveLen); s != CodecStatus::Ok) return s;
  Reader r{f.data.data()};
  DriveVoltages m;
  m.seq = r.u16(0);
  m.answers_seq = r.u16(2);
  const std::uint8_t mode = r.u8(4);
  if (mode >= kDriveModeCount) return CodecStatus::OutOfRange;
  m.mode = static_cast<DriveMode>(mode);
  if (auto s = get_voltages(f.data.data(), m.V); s != CodecStatus::Ok) return s;
  out = m;
  return CodecStatus::Ok;
}

// --- StatusReport ----------------------------------------------------------------------

CodecStatus FrameCodec::encode(const StatusReport& m, CanFrame& out) const {
  if (static_cast<std::uint8_t>(m.state) >= kRunStateCount) return CodecStatus::OutOfRange;
  CanFrame f = blank(cfg_.ids.status, kStatusLen);
  Writer w{f.data.data()};
  w.u8(0, m.seq);
  w.u8(1, static_cast<std::uint8_t>(m.state));
  w.u16(2, m.fault_code);
  w.u32(4, m.periods);
  w.u32(8, m.frames_received);
  w.u32(12, m.frames_lost);
  w.u32(16, m.bad_frames);
  w.u32(20, m.overruns);
  w.u32(24, m.stale_samples);
  seal(f);
  out = f;
  return CodecStatus::Ok;
}

CodecStatus FrameCodec::decode(const CanFrame& f, StatusReport& out) const {
  if (auto s = check(f, FrameKind::Status, kStatusLen); s != CodecStatus::Ok) return s;
  Reader r{f.data.data()};
  const std::uint8_t state = r.u8(1);
  if (state >= kRunStateCount) return CodecStatus::OutOfRange;
  StatusReport m;
  m.seq = r.u8(0);
  m.state = static_cast<RunState>(state);
  m.fault_code = r.u16(2);
  m.periods = r.u32(4);
  m.frames_received = r.u32(8);
  m.frames_lost = r.u32(12);
  m.bad_frames = r.u32(16);
  m.overruns = r.u32(20);
  m.stale_samples = r.u32(24);
  out = m;
  return CodecStatus::Ok;
}

// --- IdentifiedParams ----------------------------------------------------------------

CodecStatus FrameCodec::encode(const IdentifiedParams& m, CanFrame& out) const {
  float v[4];
  if (!to_f32(m.h_N_per_m, v[0]) || !to_f32(m.kn_N_per_m, v[1]) ||
      !to_f32(m.alpha_rad, v[2]) || !to_f32(m.Q, v[3]))
    return CodecStatus::NonFinite;
  CanFrame f = blank(cfg_.ids.params, kParamsLen);
  Writer w{f.data.data()};
  w.u8(0, m.seq);
  w.u8(1, m.flags);
  for (int k = 0; k < 4; ++k) w.f32(4 + 4 * k, v[k]);
  seal(f);
  out = f;
  return CodecStatus::Ok;
}

CodecStatus FrameCodec::decode(const CanFrame& f, IdentifiedParams& out) const {
  if (auto s = check(f, FrameKind::Params, kParamsLen); s != CodecStatus::Ok) return s;
  Reader r{f.data.data()};
  float v[4];
  for (int k = 0; k < 4; ++k) {
    v[k] = r.f32(4 + 4 * k);
    if (!std::isfinite(v[k])) return CodecStatus::NonFinite;
  }
  IdentifiedParams m;
  m.seq = r.u8(0);
  m.flags = r.u8(1);
  m.h_N_per_m = v[0];
  m.kn_N_per_m = v[1];
  m.alpha_rad = v[2];
  m.Q = v[3];
  out = m;
  return CodecStatus::Ok;
}

// --- AngleOutput -----------------------------------------------------------------------

CodecStatus FrameCodec::encode(const AngleOutput& m, CanFrame& out) const {
  float v[4];
  if (!to_f32(m.phi_rad, v[0]) || !to_f32(m.ideal_rad, v[1]) || !to_f32(m.a_m, v[2]) ||
      !to_f32(m.b_m, v[3]))
    return CodecStatus::NonFinite;
  CanFrame f = blank(cfg_.ids.angle, kAngleLen);
  Writer w{f.data.data()};
  w.u8(0, m.seq);
  w.u8(1, m.flags);
  w.u64(4, m.device_time_ns);
  for (int k = 0; k < 4; ++k) w.f32(12 + 4 * k, v[k]);
  seal(f);
  out = f;
  return CodecStatus::Ok;
}

CodecStatus FrameCodec::decode(const CanFrame& f, AngleOutput& out) const {
  if (auto s = check(f, FrameKind::Angle, kAngleLen); s != CodecStatus::Ok) return s;
  Reader r{f.data.data()};
  float v[4];
  for (int k = 0; k < 4; ++k) {
    v[k] = r.f32(12 + 4 * k);
    if (!std::isfinite(v[k])) return CodecStatus::NonFinite;
  }
  AngleOutput m;
  m.seq = r.u8(0);
  m.flags = r.u8(1);
  m.device_time_ns = r.u64(4);
  m.phi_rad = v[0];
  m.ideal_rad = v[1];
  m.a_m = v[2];
  m.b_m = v[3];
  out = m;
  return CodecStatus::Ok;
}

// --- Command -------------------------------------------------------------------------

CodecStatus FrameCodec::encode(const Command& m, CanFrame& out) const {
  const auto code = static_cast<std::uint8_t>(m.code);
  if (code < 1 || code > kCommandCodeMax) return CodecStatus::OutOfRange;
  float v[3];
  for (int k = 0; k < 3; ++k)
    if (!to_f32(m.arg[k], v[k])) return CodecStatus::NonFinite;
  CanFrame f = blank(cfg_.ids.command, kCommandLen);
  Writer w{f.data.data()};
  w.u8(0, m.seq);
  w.u8(1, code);
  w.u8(2, m.arg_u8);
  for (int k = 0; k < 3; ++k) w.f32(4 + 4 * k, v[k]);
  seal(f);
  out = f;
  return CodecStatus::Ok;
}

CodecStatus FrameCodec::decode(const CanFrame& f, Command& out) const {
  if (auto s = check(f, FrameKind::Command, kCommandLen); s != CodecStatus::Ok) return s;
  Reader r{f.data.data()};
  const std::uint8_t code = r.u8(1);
  if (code < 1 || code > kCommandCodeMax) return CodecStatus::OutOfRange;
  Command m;
  for (int k = 0; k < 3; ++k) {
    const float v = r.f32(4 + 4 * k);
    if (!std::isfinite(v)) return CodecStatus::NonFinite;
    m.arg[k] = v;
  }
  m.seq = r.u8(0);
  m.code = static_cast<CommandCode>(code);
  m.arg_u8 = r.u8(2);
  out = m;
  return CodecStatus::Ok;
}

// --- FeCommand -------------------------------------------------------------------------

CodecStatus FrameCodec::encode(const FeCommand& m, CanFrame& out) const {
  const auto code = static_cast<std::uint8_t>(m.code);
  if (code < 1 || code > kFeCommandCodeMax) return CodecStatus::OutOfRange;
  float v[3];
  for (int k = 0; k < 3; ++k)
    if (!to_f32(m.arg[k], v[k])) return CodecStatus::NonFinite;
  CanFrame f = blank(cfg_.ids.fe_command, kFeCommandLen);
  Writer w{f.data.data()};
  w.u8(0, m.seq);
  w.u8(1, code);
  w.u8(2, m.arg_u8);
  for (int k = 0; k < 3; ++k) w.f32(4 + 4 * k, v[k]);
  seal(f);
  out = f;
  return CodecStatus::Ok;
}

CodecStatus FrameCodec::decode(const CanFrame& f, FeCommand& out) const {
  if (auto s = check(f, FrameKind::FeCommand, kFeCommandLen); s != CodecStatus::Ok) return s;
  Reader r{f.data.data()};
  const std::uint8_t code = r.u8(1);
  if (code < 1 || code > kFeCommandCodeMax) return CodecStatus::OutOfRange;
  FeCommand m;
  for (int k = 0; k < 3; ++k) {
    const float v = r.f32(4 + 4 * k);
    if (!std::isfinite(v)) return CodecStatus::NonFinite;
    m.arg[k] = v;
  }
  m.seq = r.u8(0);
  m.code = static_cast<FeCommandCode>(code);
  m.arg_u8 = r.u8(2);
  out = m;
  return CodecStatus::Ok;
}

// --- FeTelemetry -----------------------------------------------------------------------

CodecStatus FrameCodec::encode(const FeTelemetry& m, CanFrame& out) const {
  const double in[7] = {m.Cx_m, m.Sx_m, m.Cy_m, m.Sy_m, m.omega_rad_s, m.u_E_V, m.u_Q_V_per_m};
  float v[7];
  for (int k = 0; k < 7; ++k)
    if (!to_f32(in[k], v[k])) return CodecStatus::NonFinite;
  if (static_cast<std::uint8_t>(m.mode) >= kFeModeCount ||
      static_cast<std::uint8_t>(m.capture) >= kCapturePhaseCount)
    return CodecStatus::OutOfRange;
  CanFrame f = blank(cfg_.ids.telemetry, kTelemetryLen);
  Writer w{f.data.data()};
  w.u16(0, m.seq);
  w.u16(2, m.status);
  w.u64(4, m.device_time_ns);
  for (int k = 0; k < 7; ++k) w.f32(12 + 4 * k, v[k]);
  w.u8(40, static_cast<std::uint8_t>(m.mode));
  w.u8(41, static_cast<std::uint8_t>(m.capture));
  w.u8(42, m.record_id);
  seal(f);
  out = f;
  return CodecStatus::Ok;
}

CodecStatus FrameCodec::decode(const CanFrame& f, FeTelemetry& out) const {
  if (auto s = check(f, FrameKind::Telemetry, kTelemetryLen); s != CodecStatus::Ok) return s;
  Reader r{f.data.data()};
  double v[7];
  for (int k = 0; k < 7; ++k) {
    const float x = r.f32(12 + 4 * k);
    if (!std::isfinite(x)) return CodecStatus::NonFinite;
    v[k] = x;
  }
  const std::uint8_t mode = r.u8(40), capture = r.u8(41);
  if (mode >= kFeModeCount || capture >= kCapturePhaseCount) return CodecStatus::OutOfRange;
  FeTelemetry m;
  m.seq = r.u16(0);
  m.status = r.u16(2);
  m.device_time_ns = r.u64(4);
  m.Cx_m = v[0];
  m.Sx_m = v[1];
  m.Cy_m = v[2];
  m.Sy_m = v[3];
  m.omega_rad_s = v[4];
  m.u_E_V = v[5];
  m.u_Q_V_per_m = v[6];
  m.mode = static_cast<FeMode>(mode);
  m.capture = static_cast<CapturePhase>(capture);
  m.record_id = r.u8(42);
  out = m;
  return CodecStatus::Ok;
}

// --- DcVoltages ------------------------------------------------------------------------

CodecStatus FrameCodec::encode(const DcVoltages& m, CanFrame& out) const {
  if (!all_finite(m.V)) return CodecStatus::NonFinite;
  CanFrame f = blank(cfg_.ids.dc, kDcVoltagesLen);
  Writer{f.data.data()}.u16(0, m.seq);
  if (auto s = put_voltages(m.V, f.data.data()); s != CodecStatus::Ok) return s;
  seal(f);
  out = f;
  return CodecStatus::Ok;
}

CodecStatus FrameCodec::decode(const CanFrame& f, DcVoltages& out) const {
  if (auto s = check(f, FrameKind::DcVoltages, kDcVoltagesLen); s != CodecStatus::Ok) return s;
  DcVoltages m;
  m.seq = Reader{f.data.data()}.u16(0);
  if (auto s = get_voltages(f.data.data(), m.V); s != CodecStatus::Ok) return s;
  out = m;
  return CodecStatus::Ok;
}

// --- AngleRate -------------------------------------------------------------------------

CodecStatus FrameCodec::encode(const AngleRate& m, CanFrame& out) const {
  float phi, rate;
  if (!to_f32(m.phi_rad, phi) || !to_f32(m.rate_rad_s, rate)) return CodecStatus::NonFinite;
  if (!std::isfinite(m.age_s)) return CodecStatus::NonFinite;
  const double age = std::round(m.age_s * 1e7);
  if (!(age >= 0 && age <= 65535)) return CodecStatus::OutOfRange;
  CanFrame f = blank(cfg_.ids.angle_rate, kAngleRateLen);
  Writer w{f.data.data()};
  w.u8(0, m.seq);
  w.u8(1, m.flags);
  w.u16(2, m.answers_seq);
  w.f32(4, phi);
  w.f32(8, rate);
  w.u16(12, static_cast<std::uint16_t>(age));
  seal(f);
  out = f;
  return CodecStatus::Ok;
}

CodecStatus FrameCodec::decode(const CanFrame& f, AngleRate& out) const {
  if (auto s = check(f, FrameKind::AngleRate, kAngleRateLen); s != CodecStatus::Ok) return s;
  Reader r{f.data.data()};
  const float phi = r.f32(4), rate = r.f32(8);
  if (!std::isfinite(phi) || !std::isfinite(rate)) return CodecStatus::NonFinite;
  AngleRate m;
  m.seq = r.u8(0);
  m.flags = r.u8(1);
  m.answers_seq = r.u16(2);
  m.phi_rad = phi;
  m.rate_rad_s = rate;
  m.age_s = 1e-7 * static_cast<double>(r.u16(12));
  out = m;
  return CodecStatus::Ok;
}

// --- DeviceTruth -----------------------------------------------------------------------

CodecStatus FrameCodec::encode(const DeviceTruth& m, CanFrame& out) const {
  float v[4];
  if (!to_f32(m.theta_true_rad, v[0]) || !to_f32(m.ideal_rad, v[1]) || !to_f32(m.Omega_rad_s, v[2]) ||
      !to_f32(m.a_m, v[3]))
    return CodecStatus::NonFinite;
  CanFrame f = blank(cfg_.ids.truth, kTruthLen);
  Writer w{f.data.data()};
  w.u8(0, m.seq);
  w.u64(4, m.device_time_ns);
  for (int k = 0; k < 4; ++k) w.f32(12 + 4 * k, v[k]);
  seal(f);
  out = f;
  return CodecStatus::Ok;
}

CodecStatus FrameCodec::decode(const CanFrame& f, DeviceTruth& out) const {
  if (auto s = check(f, FrameKind::Truth, kTruthLen); s != CodecStatus::Ok) return s;
  Reader r{f.data.data()};
  float v[4];
  for (int k = 0; k < 4; ++k) {
    v[k] = r.f32(12 + 4 * k);
    if (!std::isfinite(v[k])) return CodecStatus::NonFinite;
  }
  DeviceTruth m;
  m.seq = r.u8(0);
  m.device_time_ns = r.u64(4);
  m.theta_true_rad = v[0];
  m.ideal_rad = v[1];
  m.Omega_rad_s = v[2];
  m.a_m = v[3];
  out = m;
  return CodecStatus::Ok;
}

// --- by variant ------------------------------------------------------------------------

CodecStatus FrameCodec::encode(const Message& m, CanFrame& out) const {
  return std::visit([&](const auto& v) { return encode(v, out); }, m);
}

namespace {
template <class T>
CodecStatus decode_as(const FrameCodec& c, const CanFrame& f, Message& out) {
  T v;
  const CodecStatus s = c.decode(f, v);
  if (s == CodecStatus::Ok) out = v;
  return s;
}
}  // namespace

CodecStatus FrameCodec::decode(const CanFrame& f, Message& out) const {
  if (f.error) return CodecStatus::ErrorFrame;
  switch (kind(f)) {
    case FrameKind::Sample: return decode_as<CapacitanceSample>(*this, f, out);
    case FrameKind::Drive: return decode_as<DriveVoltages>(*this, f, out);
    case FrameKind::Status: return decode_as<StatusReport>(*this, f, out);
    case FrameKind::Params: return decode_as<IdentifiedParams>(*this, f, out);
    case FrameKind::Angle: return decode_as<AngleOutput>(*this, f, out);
    case FrameKind::Command: return decode_as<Command>(*this, f, out);
    case FrameKind::FeCommand: return decode_as<FeCommand>(*this, f, out);
    case FrameKind::Telemetry: return decode_as<FeTelemetry>(*this, f, out);
    case FrameKind::DcVoltages: return decode_as<DcVoltages>(*this, f, out);
    case FrameKind::AngleRate: return decode_as<AngleRate>(*this, f, out);
    case FrameKind::Truth: return decode_as<DeviceTruth>(*this, f, out);
    case FrameKind::None: break;
  }
  return CodecStatus::UnknownId;
}

}  // namespace gyro::bus
