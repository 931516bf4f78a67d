#include "gyro/process/transport.hpp"

#include "gyro/bus/socketcan.hpp"
#include "gyro/bus/udp_bus.hpp"

namespace gyro::process {

std::unique_ptr<bus::Transport> open_transport(const bus::BusConfig& cfg, std::size_t node,
                                               const std::vector<std::uint32_t>& socketcan_ids,
                                               std::string& error) {
  if (cfg.transport == "udp") return bus::UdpBus::open(cfg, node, error);  // checks the node index
  if (cfg.transport == "socketcan") return bus::SocketCanBus::open(cfg, socketcan_ids, error);
  error = "unknown transport \"" + cfg.transport + "\" (udp | socketcan)";
  return nullptr;
}

std::vector<std::uint32_t> runner_ids(const bus::BusConfig& cfg) { return {cfg.ids.sample, cfg.ids.command}; }
std::vector<std::uint32_t> frontend_runner_ids(const bus::BusConfig& cfg) {
  return {cfg.ids.telemetry, cfg.ids.command};
}
std::vector<std::uint32_t> emulator_ids(const bus::BusConfig& cfg) { return {cfg.ids.command, cfg.ids.drive}; }
std::vector<std::uint32_t> frontend_emulator_ids(const bus::BusConfig& cfg) {
  return {cfg.ids.command, cfg.ids.fe_command, cfg.ids.dc, cfg.ids.angle_rate, cfg.ids.isotp_fc};
}

}  // namespace gyro::process
