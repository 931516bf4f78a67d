// udp_pingpong: the physical limit for the lockstep benchmark.  Two processes bounce one
// UDP datagram each way on loopback, as fast as the kernel allows: blocking recv, no
// poll/epoll, connected sockets, no allocation in the loop.  64-byte payloads by
// default: about one cannelloni v2 frame (5-byte header + 5-byte frame header + 48 bytes
// of CAN FD data is 58).  `gyro-hil bench --transport udp` is compared against it
// (the lockstep throughput is reported as a ratio to it, measured in the same run).
//
// Usage:
//   udp_pingpong [N] [--payload BYTES] [--warmup W] [--json FILE]
//       fork a server child and run N round trips (default 200000) against it
//   udp_pingpong server PORT [--payload BYTES]
//       echo datagrams on 127.0.0.1:PORT until a 1-byte datagram 0xFF (or 10 s silence)
//   udp_pingpong client PORT N [--payload BYTES] [--warmup W] [--json FILE]
//       run N round trips against a server on 127.0.0.1:PORT, then stop it
// The client prints one JSON object on stdout (and to FILE with --json):
//   {"tool": "udp_pingpong", "payload_bytes": 64, "round_trips": N, "warmup": W,
//    "duration_s": .., "round_trips_per_s": ..,
//    "rtt_us": {"min": .., "avg": .., "p50": .., "p99": .., "max": ..}}
// Exit status 0; 1 on a socket error or a lost datagram (2 s without an answer);
// 2 on bad arguments.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <string>
#include <string_view>
#include <vector>

namespace {

constexpr std::uint8_t kStop = 0xFF;
constexpr std::size_t kMaxPayload = 65507;

[[noreturn]] void die(const char* what) {
  std::fprintf(stderr, "udp_pingpong: %s: %s\n", what, std::strerror(errno));
  std::exit(1);
}

[[noreturn]] void usage(const char* why) {
  std::fprintf(stderr,
               "udp_pingpong: %s\n"
               "usage: udp_pingpong [N] [--payload BYTES] [--warmup W] [--json FILE]\n"
               "       udp_pingpong server PORT [--payload BYTES]\n"
               "       udp_pingpong client PORT N [--payload BYTES] [--warmup W] "
               "[--json FILE]\n",
               why);
  std::exit(2);
}

long parse_long(const char* s, long lo, long hi, const char* what) {
  char* end = nullptr;
  errno = 0;
  const long v = std::strtol(s, &end, 10);
  if (errno != 0 || end == s || *end != '\0' || v < lo || v > hi) {
    std::string m = std::string("bad ") + what + " '" + s + "'";
    usage(m.c_str());
  }
  return v;
}

std::int64_t now_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

sockaddr_in loopback(std::uint16_t port) {
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(port);
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  return a;
}

void set_timeout(int fd, int seconds) {
  timeval tv{seconds, 0};
  if (setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv) != 0) die("SO_RCVTIMEO");
}

// A UDP socket bound to 127.0.0.1:port (0 = any free port).
int bound_socket(std::uint16_t port) {
  const int fd = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (fd < 0) die("socket");
  const sockaddr_in a = loopback(port);
  if (bind(fd, reinterpret_cast<const sockaddr*>(&a), sizeof a) != 0) die("bind");
  return fd;
}

std::uint16_t port_of(int fd) {
  sockaddr_in a{};
  socklen_t len = sizeof a;
  if (getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) != 0) die("getsockname");
  return ntohs(a.sin_port);
}

// Echoes every datagram back to its sender; connects to the first peer so that the loop
// is recv/send on a connected socket.  Returns at the stop datagram or 10 s of silence.
int serve(int fd, std::size_t payload) {
  std::vector<std::uint8_t> buf(std::max<std::size_t>(payload, 1) + 1);
  set_timeout(fd, 10);
  sockaddr_in peer{};
  socklen_t plen = sizeof peer;
  ssize_t n = recvfrom(fd, buf.data(), buf.size(), 0, reinterpret_cast<sockaddr*>(&peer),
                       &plen);
  if (n < 0) {
    if (errno == EAGAIN || errno == EWOULDBLOCK) return 0;  // nobody came
    die("recvfrom");
  }
  if (connect(fd, reinterpret_cast<const sockaddr*>(&peer), plen) != 0) die("connect");
  for (;;) {
    if (n == 1 && buf[0] == kStop) return 0;
    if (send(fd, buf.data(), static_cast<std::size_t>(n), 0) != n) die("send");
    n = recv(fd, buf.data(), buf.size(), 0);
    if (n < 0) {
      if (errno == EINTR) continue;
      if (errno == EAGAIN || errno == EWOULDBLOCK) return 0;
      die("recv");
    }
  }
}

struct ClientOpts {
  long n = 200000;
  long warmup = 2000;
  std::size_t payload = 64;
  std::string json;
};

double percentile_us(std::vector<std::uint32_t>& sorted_ns, double p) {
  if (sorted_ns.empty()) return 0.0;
  // nearest rank
  const std::size_t k = static_cast<std::size_t>(
      std::clamp(std::ceil(p / 100.0 * static_cast<double>(sorted_ns.size())), 1.0,
                 static_cast<double>(sorted_ns.size())));
  return sorted_ns[k - 1] / 1000.0;
}

int run_client(std::uint16_t port, const ClientOpts& o) {
  const int fd = bound_socket(0);
  const sockaddr_in srv = loopback(port);
  if (connect(fd, reinterpret_cast<const sockaddr*>(&srv), sizeof srv) != 0) die("connect");
  set_timeout(fd, 2);
  std::vector<std::uint8_t> out(o.payload, 0x5A), in(o.payload + 1);
  std::vector<std::uint32_t> rtt(static_cast<std::size_t>(o.n));
  const std::size_t want = o.payload;

  auto round_trip = [&](std::uint32_t i) -> bool {
    if (want >= 4) std::memcpy(out.data(), &i, 4);  // a counter, checked on return
    if (send(fd, out.data(), want, 0) != static_cast<ssize_t>(want)) die("send");
    for (;;) {
      const ssize_t n = recv(fd, in.data(), in.size(), 0);
      if (n < 0) {
        if (errno == EINTR) continue;
        if (errno == EAGAIN || errno == EWOULDBLOCK) return false;
        die("recv");
      }
      if (static_cast<std::size_t>(n) == want &&
          (want < 4 || std::memcmp(in.data(), &i, 4) == 0))
        return true;
      // a stale echo (cannot happen on loopback without loss): wait for ours
    }
  };

  for (long i = 0; i < o.warmup; ++i)
    if (!round_trip(static_cast<std::uint32_t>(i))) {
      std::fprintf(stderr, "udp_pingpong: no answer from port %u during warm-up\n", port);
      return 1;
    }
  const std::int64_t t0 = now_ns();
  std::int64_t prev = t0;
  for (long i = 0; i < o.n; ++i) {
    if (!round_trip(static_cast<std::uint32_t>(i + o.warmup))) {
      std::fprintf(stderr, "udp_pingpong: round trip %ld lost (2 s without answer)\n", i);
      return 1;
    }
    const std::int64_t t = now_ns();
    rtt[static_cast<std::size_t>(i)] =
        static_cast<std::uint32_t>(std::min<std::int64_t>(t - prev, UINT32_MAX));
    prev = t;
  }
  const std::int64_t t1 = prev;
  const std::uint8_t stop = kStop;
  (void)send(fd, &stop, 1, 0);
  close(fd);

  const double dur = static_cast<double>(t1 - t0) * 1e-9;
  double sum = 0;
  for (auto v : rtt) sum += v;
  std::sort(rtt.begin(), rtt.end());
  char text[512];
  std::snprintf(text, sizeof text,
                "{\"tool\": \"udp_pingpong\", \"transport\": \"udp\", \"host\": \"127.0.0.1\", "
                "\"payload_bytes\": %zu, \"round_trips\": %ld, \"warmup\": %ld, "
                "\"duration_s\": %.6f, \"round_trips_per_s\": %.1f, "
                "\"rtt_us\": {\"min\": %.3f, \"avg\": %.3f, \"p50\": %.3f, \"p99\": %.3f, "
                "\"max\": %.3f}}\n",
                o.payload, o.n, o.warmup, dur, static_cast<double>(o.n) / dur, rtt.front() / 1000.0,
                sum / static_cast<double>(rtt.size()) / 1000.0, percentile_us(rtt, 50),
                percentile_us(rtt, 99), rtt.back() / 1000.0);
  std::fputs(text, stdout);
  if (!o.json.empty()) {
    FILE* f = std::fopen(o.json.c_str(), "w");
    if (!f || std::fputs(text, f) < 0 || std::fclose(f) != 0) die(o.json.c_str());
  }
  return 0;
}

// Parses the options after the positional arguments.
void parse_opts(int argc, char** argv, int first, ClientOpts& o, bool client) {
  for (int i = first; i < argc; ++i) {
    const std::string_view a = argv[i];
    if (i + 1 >= argc) usage(("option without value: " + std::string(a)).c_str());
    if (a == "--payload")
      o.payload = static_cast<std::size_t>(parse_long(argv[++i], 1, kMaxPayload, "payload"));
    else if (client && a == "--warmup")
      o.warmup = parse_long(argv[++i], 0, 100000000, "warmup");
    else if (client && a == "--json")
      o.json = argv[++i];
    else
      usage(("unknown option " + std::string(a)).c_str());
  }
}

}  // namespace

int main(int argc, char** argv) {
  ClientOpts o;
  const std::string_view mode = argc > 1 ? argv[1] : "";
  if (mode == "-h" || mode == "--help") usage("one datagram each way, as fast as possible");
  if (mode == "server") {
    if (argc < 3) usage("server needs PORT");
    const auto port = static_cast<std::uint16_t>(parse_long(argv[2], 1, 65535, "port"));
    parse_opts(argc, argv, 3, o, false);
    const int fd = bound_socket(port);
    return serve(fd, o.payload);
  }
  if (mode == "client") {
    if (argc < 4) usage("client needs PORT N");
    const auto port = static_cast<std::uint16_t>(parse_long(argv[2], 1, 65535, "port"));
    o.n = parse_long(argv[3], 1, 1000000000, "N");
    parse_opts(argc, argv, 4, o, true);
    return run_client(port, o);
  }
  int first = 1;
  if (argc > 1 && argv[1][0] != '-') {
    o.n = parse_long(argv[1], 1, 1000000000, "N");
    first = 2;
  }
  parse_opts(argc, argv, first, o, true);
  const int sfd = bound_socket(0);  // bound before the fork: no race with the client
  const std::uint16_t port = port_of(sfd);
  std::fflush(stdout);
  const pid_t pid = fork();
  if (pid < 0) die("fork");
  if (pid == 0) _exit(serve(sfd, o.payload));
  close(sfd);
  const int rc = run_client(port, o);
  int status = 0;
  if (rc != 0) kill(pid, SIGTERM);
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  if (rc == 0 && !(WIFEXITED(status) && WEXITSTATUS(status) == 0)) {
    std::fprintf(stderr, "udp_pingpong: server process failed\n");
    return 1;
  }
  return rc;
}
