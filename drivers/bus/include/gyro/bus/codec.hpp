// Codec of the project's CAN FD frames.  Little-endian; every frame starts with a sequence
// counter and ends with a CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection,
// no final xor; check("123456789") = 0x29B1) over all bytes before it, stored
// little-endian in the frame's last two bytes.  Reserved bytes are sent as 0 and ignored.
//
// Capacitances and voltages travel as scaled int32 (what ADC/DAC boards speak; exact, and
// a DBC factor/offset), with the LSB and offset from BusConfig; derived quantities
// (identified parameters, angles) as IEEE float32.
//
//  frame              id    len  layout (byte offset: type field)
//  Command            0x050  20  0:u8 seq 1:u8 code 2:u8 arg_u8 3:u8 rsv 4:f32 arg0
//                                8:f32 arg1 12:f32 arg2 16:u16 rsv 18:u16 crc
//  DriveVoltages      0x110  48  0:u16 seq 2:u16 answers_seq 4:u8 mode 5:u8 rsv
//                                6:u16 rsv 8:i32 V[8] (voltage_lsb_V) 40:6 rsv 46:u16 crc
//  CapacitanceSample  0x120  48  0:u16 seq 2:u64 device_time_ns 10:u16 status bits
//                                12:i32 C[8] (capacitance_lsb_fF, offset) 44:u16 rsv
//                                46:u16 crc
//  Status             0x200  32  0:u8 seq 1:u8 state 2:u16 fault_code 4:u32 periods
//                                8:u32 frames_received 12:u32 frames_lost 16:u32 bad_frames
//                                20:u32 overruns 24:u32 stale_samples 28:u16 rsv 30:u16 crc
//  IdentifiedParams   0x210  24  0:u8 seq 1:u8 flags 2:u16 rsv 4:f32 h_N_per_m
//                                8:f32 kn_N_per_m 12:f32 alpha_rad 16:f32 Q 20:u16 rsv
//                                22:u16 crc
//  AngleOutput        0x220  32  0:u8 seq 1:u8 flags 2:u16 rsv 4:u64 device_time_ns
//                                12:f32 phi_rad 16:f32 ideal_rad (0: unknown to the
//                                runner; DeviceTruth carries it) 20:f32 a_m 24:f32 b_m
//                                28:u16 rsv 30:u16 crc
//
// Front-end mode (docs/frontend.md §4):
//  FeCommand          0x060  20  as Command (code: FeCommandCode)
//  FeTelemetry        0x130  48  0:u16 seq 2:u16 status bits 4:u64 device_time_ns
//                                12:f32 Cx_m 16:f32 Sx_m 20:f32 Cy_m 24:f32 Sy_m
//                                28:f32 omega_rad_s 32:f32 u_E_V 36:f32 u_Q_V_per_m
//                                40:u8 mode 41:u8 capture phase 42:u8 record_id 43:3 rsv
//                                46:u16 crc
//  DcVoltages         0x140  48  0:u16 seq 2:6 rsv 8:i32 V[8] (voltage_lsb_V) 40:6 rsv
//                                46:u16 crc
//  AngleRate          0x222  16  0:u8 seq 1:u8 flags 2:u16 answers_seq 4:f32 phi_rad
//                                8:f32 rate_rad_s 12:u16 age (0.1 us) 14:u16 crc
//  DeviceTruth        0x230  32  0:u8 seq 1:3 rsv 4:u64 device_time_ns 12:f32 theta_true_rad
//                                16:f32 ideal_rad 20:f32 Omega_rad_s 24:f32 a_m 28:u16 rsv
//                                30:u16 crc
// The ISO-TP record transfer (0x700 / 0x701) is not a codec frame: kind() gives None.
//
// Electrode order in the value types: 0..3 = x1..x4, 4..7 = y1..y4; the wire order is
// BusConfig::sense_map / drive_map (wire slot k carries electrode map[k]).
//
// Decoding never throws and never reads beyond `len`; encoding refuses (with a status,
// no frame) values that are not finite or beyond the configured range.  Pure and
// real-time safe (no allocation).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>
#include <variant>

#include "gyro/bus/bus_config.hpp"
#include "gyro/bus/can_frame.hpp"

namespace gyro::bus {

enum class CodecStatus : std::uint8_t {
  Ok,
  UnknownId,    // not one of the configured IDs (or wrong 11/29-bit width)
  WrongLength,  // length (or classic/FD kind, RTR) does not match the frame type
  BadCheck,     // CRC mismatch
  NonFinite,    // NaN or infinity in a float field (or handed to the encoder)
  OutOfRange,   // enum value unknown, voltage beyond the limit, raw value saturates
  ErrorFrame,   // a CAN error frame (counted by the caller as a bus error)
};
std::string_view to_string(CodecStatus s);

std::uint16_t crc16_ccitt(std::span<const std::uint8_t> bytes, std::uint16_t crc = 0xFFFF);

// --- value types ---------------------------------------------------------------------

// CapacitanceSample::status bits (the rest are free for a board's own use).
inline constexpr std::uint16_t kSampleOverrange = 0x0001;  // a channel clipped (ADC)
inline constexpr std::uint16_t kSampleStale = 0x0002;      // source repeated an old sample
inline constexpr std::uint16_t kSampleFaultInjected = 0x8000;  // emulator test mode

struct CapacitanceSample {
  std::uint16_t seq = 0;
  std::uint64_t device_time_ns = 0;
  std::uint16_t status = 0;
  std::array<double, 8> C_fF{};
};

enum class DriveMode : std::uint8_t { Safe = 0, Excite = 1, Free = 2, Operate = 3 };
inline constexpr std::uint8_t kDriveModeCount = 4;

struct DriveVoltages {
  std::uint16_t seq = 0;
  std::uint16_t answers_seq = 0;  // seq of the CapacitanceSample this answers
  DriveMode mode = DriveMode::Safe;
  std::array<double, 8> V{};  // electrode voltages, V
};

enum class RunState : std::uint8_t { Idle = 0, Calibrate = 1, Trim = 2, Operate = 3, Fault = 4 };
inline constexpr std::uint8_t kRunStateCount = 5;
std::string_view to_string(RunState s);

struct StatusReport {
  std::uint8_t seq = 0;
  RunState state = RunState::Idle;
  std::uint16_t fault_code = 0;  // 0 = none; meanings belong to the sender
  std::uint32_t periods = 0;
  std::uint32_t frames_received = 0;
  std::uint32_t frames_lost = 0;
  std::uint32_t bad_frames = 0;
  std::uint32_t overruns = 0;
  std::uint32_t stale_samples = 0;
};

inline constexpr std::uint8_t kParamsValid = 0x01;     // identification converged
inline constexpr std::uint8_t kParamsVerified = 0x02;  // second (verification) run

struct IdentifiedParams {
  std::uint8_t seq = 0;
  std::uint8_t flags = 0;
  double h_N_per_m = 0, kn_N_per_m = 0, alpha_rad = 0, Q = 0;  // float32 on the wire
};

inline constexpr std::uint8_t kAngleValid = 0x01;

struct AngleOutput {
  std::uint8_t seq = 0;
  std::uint8_t flags = 0;
  std::uint64_t device_time_ns = 0;  // the device time phi refers to (gyro-rt: its read-out
                                     // window's centre, runner.angle_window_s / 2 back)
  double phi_rad = 0;    // precession (pattern) angle since OPERATE's release, unwrapped
  // The ideal angle -integral of Omega dt, where the sender knows Omega.  0: unknown to
  // the sender; gyro-rt always sends 0 (it measures the rate, it is not told it), and the
  // emulator's DeviceTruth frame carries the ideal angle at the same device times.
  double ideal_rad = 0;
  double a_m = 0, b_m = 0;  // semi-axes
};

// Commands and their arguments (meanings are the receiver's; listed for cansend users):
//  StartCalibration  arg_u8 = method (0 auto, 1 deflect-and-release, 2 energy drive)
//  Operate, Rearm, Stop  no arguments
//  SetRotationProfile arg_u8 = kind (0 constant, 1 sine), arg0 = rate rad/s (constant) or
//                    offset rad/s, arg1 = amplitude rad/s, arg2 = frequency Hz (sine)
//  AddPerturbation   arg0 = delta h_rel, arg1 = delta alpha rad
//  InjectFault       arg_u8 = kind (0 clear, 1 drop, 2 delay, 3 corrupt, 4 silence,
//                    5 drop the next arg0 sample transmissions; front-end mode also
//                    6..9 drop, reorder, duplicate, corrupt the record's ISO-TP segments),
//                    arg0 = probability or count, arg1 = duration s, arg2 = delay s
enum class CommandCode : std::uint8_t {
  StartCalibration = 1,
  Operate = 2,
  Rearm = 3,
  Stop = 4,
  SetRotationProfile = 5,
  AddPerturbation = 6,
  InjectFault = 7,
};
inline constexpr std::uint8_t kCommandCodeMax = 7;
std::string_view to_string(CommandCode c);

struct Command {
  std::uint8_t seq = 0;
  CommandCode code = CommandCode::Stop;
  std::uint8_t arg_u8 = 0;
  std::array<double, 3> arg{};  // float32 on the wire
};

// --- front-end mode (docs/frontend.md) -------------------------------------------------

// FeCommand codes; the arguments of each are in docs/frontend.md §4.  The codec checks
// the code and that the arguments are finite; the front end judges the rest.
enum class FeCommandCode : std::uint8_t {
  SetMode = 1,
  SetEnergyLoop = 2,
  SetQuadLoop = 3,
  SetPll = 4,
  SetCaptureTiming = 5,
  StartCapture = 6,
  RequestBlocks = 7,
};
inline constexpr std::uint8_t kFeCommandCodeMax = 7;
std::string_view to_string(FeCommandCode c);

struct FeCommand {
  std::uint8_t seq = 0;
  FeCommandCode code = FeCommandCode::SetMode;
  std::uint8_t arg_u8 = 0;
  std::array<double, 3> arg{};  // float32 on the wire
};

enum class FeMode : std::uint8_t { Safe = 0, Hold = 1, Run = 2, Capture = 3 };
inline constexpr std::uint8_t kFeModeCount = 4;
std::string_view to_string(FeMode m);

enum class CapturePhase : std::uint8_t { Idle = 0, Settle = 1, Ramp = 2, Hold = 3, Record = 4, Transfer = 5 };
inline constexpr std::uint8_t kCapturePhaseCount = 6;
std::string_view to_string(CapturePhase p);

// FeTelemetry::status bits (0x0002 is free: the sample mode's "stale").
inline constexpr std::uint16_t kFeOverrange = 0x0001;        // a read-out channel clipped
inline constexpr std::uint16_t kFeDeadline = 0x0004;         // no runner frame: electrodes at 0 V
inline constexpr std::uint16_t kFePullIn = 0x0008;           // the mass hit the stop
inline constexpr std::uint16_t kFePllLocked = 0x0010;
inline constexpr std::uint16_t kFeEnergySaturated = 0x0020;
inline constexpr std::uint16_t kFeQuadSaturated = 0x0040;
inline constexpr std::uint16_t kFeCommandRefused = 0x0080;   // for one tick
inline constexpr std::uint16_t kFeRecordReady = 0x0100;
inline constexpr std::uint16_t kFeFaultInjected = 0x8000;    // emulator test mode

// One tick of the front end: the demodulated x and y (x ~ Cx cos psi + Sx sin psi) and
// the loops' state.  Floats are float32 on the wire.
struct FeTelemetry {
  std::uint16_t seq = 0, status = 0;
  std::uint64_t device_time_ns = 0;  // end of the tick
  double Cx_m = 0, Sx_m = 0, Cy_m = 0, Sy_m = 0;
  double omega_rad_s = 0;   // the PLL's frequency
  double u_E_V = 0;         // the energy loop's effort
  double u_Q_V_per_m = 0;   // the quadrature loop's effort
  FeMode mode = FeMode::Safe;
  CapturePhase capture = CapturePhase::Idle;
  std::uint8_t record_id = 0;  // of the last capture
};

// The eight DC electrode voltages (the trim), scaled and limited like DriveVoltages.
struct DcVoltages {
  std::uint16_t seq = 0;
  std::array<double, 8> V{};  // electrode order 0..7 = x1..x4, y1..y4; V
};

inline constexpr std::uint8_t kAngleRateValid = 0x01;   // OPERATE
inline constexpr std::uint8_t kAngleRateRetrim = 0x02;  // re-trim active

struct AngleRate {
  std::uint8_t seq = 0, flags = 0;
  std::uint16_t answers_seq = 0;  // the FeTelemetry it answers
  double phi_rad = 0;     // pattern angle since OPERATE, unwrapped
  double rate_rad_s = 0;  // the estimate of Omega
  // phi's and the rate's instant, this long before the answered telemetry's device time
  // (0: at it).  On the wire in 0.1 us steps, 0 .. kAngleRateMaxAge_s.
  double age_s = 0;
};
inline constexpr double kAngleRateMaxAge_s = 65535e-7;

// The emulator's truth (a real board does not send it).
struct DeviceTruth {
  std::uint8_t seq = 0;
  std::uint64_t device_time_ns = 0;
  double theta_true_rad = 0;  // the plant's pattern angle, unwrapped
  double ideal_rad = 0;       // -integral of Omega dt
  double Omega_rad_s = 0;
  double a_m = 0;
};

// The averaged variables of docs/frontend.md §3 from one telemetry frame.  Pure, real-time
// safe.  theta_rad = 0.5 atan2(S, R), in (-pi/2, pi/2].
struct AveragedVariables {
  double E, Q, R, S, L, theta_rad;
};
AveragedVariables averaged_variables(const FeTelemetry& t);

using Message = std::variant<CapacitanceSample, DriveVoltages, StatusReport, IdentifiedParams,
                             AngleOutput, Command, FeCommand, FeTelemetry, DcVoltages, AngleRate,
                             DeviceTruth>;

enum class FrameKind : std::uint8_t {
  None, Sample, Drive, Status, Params, Angle, Command,
  FeCommand, Telemetry, DcVoltages, AngleRate, Truth,
};

// Payload lengths (all valid CAN FD lengths).
inline constexpr std::uint8_t kSampleLen = 48;
inline constexpr std::uint8_t kDriveLen = 48;
inline constexpr std::uint8_t kStatusLen = 32;
inline constexpr std::uint8_t kParamsLen = 24;
inline constexpr std::uint8_t kAngleLen = 32;
inline constexpr std::uint8_t kCommandLen = 20;
inline constexpr std::uint8_t kFeCommandLen = 20;
inline constexpr std::uint8_t kTelemetryLen = 48;
inline constexpr std::uint8_t kDcVoltagesLen = 48;
inline constexpr std::uint8_t kAngleRateLen = 16;
inline constexpr std::uint8_t kTruthLen = 32;

class FrameCodec {
 public:
  explicit FrameCodec(BusConfig cfg = {});
  const BusConfig& config() const { return cfg_; }

  // Which frame type a frame's ID (and width) names; None for foreign IDs and errors.
  FrameKind kind(const CanFrame& f) const;

  CodecStatus encode(const CapacitanceSample& m, CanFrame& out) const;
  CodecStatus encode(const DriveVoltages& m, CanFrame& out) const;
  CodecStatus encode(const StatusReport& m, CanFrame& out) const;
  CodecStatus encode(const IdentifiedParams& m, CanFrame& out) const;
  CodecStatus encode(const AngleOutput& m, CanFrame& out) const;
  CodecStatus encode(const Command& m, CanFrame& out) const;
  CodecStatus encode(const FeCommand& m, CanFrame& out) const;
  CodecStatus encode(const FeTelemetry& m, CanFrame& out) const;
  CodecStatus encode(const DcVoltages& m, CanFrame& out) const;
  CodecStatus encode(const AngleRate& m, CanFrame& out) const;
  CodecStatus encode(const DeviceTruth& m, CanFrame& out) const;
  CodecStatus encode(const Message& m, CanFrame& out) const;

  // Typed decoders: UnknownId when the frame is not of that type.  `out` is written only
  // on Ok.
  CodecStatus decode(const CanFrame& f, CapacitanceSample& out) const;
  CodecStatus decode(const CanFrame& f, DriveVoltages& out) const;
  CodecStatus decode(const CanFrame& f, StatusReport& out) const;
  CodecStatus decode(const CanFrame& f, IdentifiedParams& out) const;
  CodecStatus decode(const CanFrame& f, AngleOutput& out) const;
  CodecStatus decode(const CanFrame& f, Command& out) const;
  CodecStatus decode(const CanFrame& f, FeCommand& out) const;
  CodecStatus decode(const CanFrame& f, FeTelemetry& out) const;
  CodecStatus decode(const CanFrame& f, DcVoltages& out) const;
  CodecStatus decode(const CanFrame& f, AngleRate& out) const;
  CodecStatus decode(const CanFrame& f, DeviceTruth& out) const;
  // Any of the above by ID.
  CodecStatus decode(const CanFrame& f, Message& out) const;

 private:
  CodecStatus check(const CanFrame& f, FrameKind want, std::uint8_t len) const;
  CanFrame blank(std::uint32_t id, std::uint8_t len) const;
  // The eight voltages of DriveVoltages / DcVoltages at byte 8, in drive_map order.
  CodecStatus put_voltages(const std::array<double, 8>& V, std::uint8_t* data) const;
  CodecStatus get_voltages(const std::uint8_t* data, std::array<double, 8>& V) const;
  BusConfig cfg_;
};

// Puts a CRC over bytes [0, len-2) into the last two bytes of `f` (for tools and tests
// that build or corrupt frames by hand).
void seal(CanFrame& f);

}  // namespace gyro::bus
