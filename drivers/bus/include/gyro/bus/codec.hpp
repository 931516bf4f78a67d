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
//                    5 drop the next arg0 sample transmissions),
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

using Message = std::variant<CapacitanceSample, DriveVoltages, StatusReport, IdentifiedParams,
                             AngleOutput, Command>;

enum class FrameKind : std::uint8_t { None, Sample, Drive, Status, Params, Angle, Command };

// Payload lengths (all valid CAN FD lengths).
inline constexpr std::uint8_t kSampleLen = 48;
inline constexpr std::uint8_t kDriveLen = 48;
inline constexpr std::uint8_t kStatusLen = 32;
inline constexpr std::uint8_t kParamsLen = 24;
inline constexpr std::uint8_t kAngleLen = 32;
inline constexpr std::uint8_t kCommandLen = 20;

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
  CodecStatus encode(const Message& m, CanFrame& out) const;

  // Typed decoders: UnknownId when the frame is not of that type.  `out` is written only
  // on Ok.
  CodecStatus decode(const CanFrame& f, CapacitanceSample& out) const;
  CodecStatus decode(const CanFrame& f, DriveVoltages& out) const;
  CodecStatus decode(const CanFrame& f, StatusReport& out) const;
  CodecStatus decode(const CanFrame& f, IdentifiedParams& out) const;
  CodecStatus decode(const CanFrame& f, AngleOutput& out) const;
  CodecStatus decode(const CanFrame& f, Command& out) const;
  // Any of the above by ID.
  CodecStatus decode(const CanFrame& f, Message& out) const;

 private:
  CodecStatus check(const CanFrame& f, FrameKind want, std::uint8_t len) const;
  CanFrame blank(std::uint32_t id, std::uint8_t len) const;
  BusConfig cfg_;
};

// Puts a CRC over bytes [0, len-2) into the last two bytes of `f` (for tools and tests
// that build or corrupt frames by hand).
void seal(CanFrame& f);

}  // namespace gyro::bus
