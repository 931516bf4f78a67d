// The one place a process's transport is chosen from the [bus] table.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "gyro/bus/bus_config.hpp"
#include "gyro/bus/transport.hpp"

namespace gyro::process {

// cfg.transport "udp": node `node` of cfg.udp_ports on the UDP bus; "socketcan":
// cfg.interface with a kernel receive filter on `socketcan_ids` (the frames this process
// acts on; the kernel drops the rest before they cost a wake-up).  On failure nullptr and
// `error` names the cause (an unknown transport, a node without a port, an interface
// that does not exist or does not carry CAN FD).  Never throws; not real-time safe (call
// before the loop).
std::unique_ptr<bus::Transport> open_transport(const bus::BusConfig& cfg, std::size_t node,
                                               const std::vector<std::uint32_t>& socketcan_ids,
                                               std::string& error);

// The frames each process listens to on SocketCAN.
std::vector<std::uint32_t> runner_ids(const bus::BusConfig& cfg);    // samples, commands
std::vector<std::uint32_t> emulator_ids(const bus::BusConfig& cfg);  // commands, drives
// Front-end mode's runner: telemetry and commands (the record's ISO-TP frames go to the
// kernel's CAN_ISOTP socket, not to this one).
std::vector<std::uint32_t> frontend_runner_ids(const bus::BusConfig& cfg);
// Front-end mode's emulator: commands, FeCommands, DcVoltages, AngleRates and the record's
// ISO-TP flow control.
std::vector<std::uint32_t> frontend_emulator_ids(const bus::BusConfig& cfg);

}  // namespace gyro::process
