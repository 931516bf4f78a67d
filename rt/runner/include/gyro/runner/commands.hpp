// The state machine's command rules (docs/design.md §5), shared by the sample mode's Runner
// and the front-end mode's FrontEndRunner: which command acts in which state.  Pure.
#pragma once

#include <cstdint>

#include "gyro/bus/codec.hpp"

namespace gyro {

enum class CommandAction : std::uint8_t {
  Refuse,            // a runner command outside its state: refused and counted
  StartCalibration,  // IDLE -> CALIBRATE
  Operate,           // TRIM (verified) -> OPERATE
  Rearm,             // FAULT -> IDLE
  Stop,              // any state: IDLE, and the process ends
  NotOurs,           // addressed to the emulator (rotation, perturbation, faults)
};

// `trim_done`: TRIM has verified its trim (the Operate command's condition).
constexpr CommandAction command_action(bus::RunState s, bool trim_done, bus::CommandCode c) {
  using bus::CommandCode;
  using bus::RunState;
  switch (c) {
    case CommandCode::StartCalibration:
      return s == RunState::Idle ? CommandAction::StartCalibration : CommandAction::Refuse;
    case CommandCode::Operate:
      return s == RunState::Trim && trim_done ? CommandAction::Operate : CommandAction::Refuse;
    case CommandCode::Rearm: return s == RunState::Fault ? CommandAction::Rearm : CommandAction::Refuse;
    case CommandCode::Stop: return CommandAction::Stop;
    default: return CommandAction::NotOurs;
  }
}

}  // namespace gyro
