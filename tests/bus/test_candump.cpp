// candump -L logs, written and read (drivers/bus/src/candump.cpp).
#include <gtest/gtest.h>

#include <sstream>

#include "gyro/bus/candump.hpp"
#include "gyro/bus/codec.hpp"
#include "frames.hpp"

using namespace gyro::bus;
using namespace gyro::bus::testing;

TEST(DriversCandump, FormatsLikeCandump) {
  LogRecord r;
  r.time_us = 1699999999123456;
  r.interface = "vcan0";
  r.frame = make_classic_frame(0x123, bytes({0xDE, 0xAD, 0xBE, 0xEF}));
  EXPECT_EQ(format_candump_line(r), "(1699999999.123456) vcan0 123#DEADBEEF");
  r.frame = make_fd_frame(0x123, bytes({0xDE, 0xAD, 0xBE, 0xEF}));
  EXPECT_EQ(format_candump_line(r), "(1699999999.123456) vcan0 123##1DEADBEEF");
  r.frame.brs = false;
  r.frame.esi = true;
  EXPECT_EQ(format_candump_frame(r.frame), "123##2DEADBEEF");
  r.frame = make_classic_frame(0x1234567, bytes({}), true);
  EXPECT_EQ(format_candump_frame(r.frame), "01234567#");
  r.frame.rtr = true;
  r.frame.len = 3;
  EXPECT_EQ(format_candump_frame(r.frame), "01234567#R3");
  CanFrame e;
  e.error = true;
  e.id = 0x004;
  e.len = 8;
  e.data[1] = 0x04;
  EXPECT_EQ(format_candump_frame(e), "20000004#0004000000000000");
  r.time_us = 5;
  r.frame = make_classic_frame(0x7FF, bytes({1}));
  EXPECT_EQ(format_candump_line(r), "(0000000000.000005) vcan0 7FF#01");
}

TEST(DriversCandump, ParsesEveryKind) {
  LogRecord r;
  std::string why;
  ASSERT_TRUE(parse_candump_line("(1699999999.123456) vcan0 123#DEADBEEF", r, why)) << why;
  EXPECT_EQ(r.time_us, 1699999999123456);
  EXPECT_EQ(r.interface, "vcan0");
  EXPECT_EQ(r.frame, make_classic_frame(0x123, bytes({0xDE, 0xAD, 0xBE, 0xEF})));
  ASSERT_TRUE(parse_candump_line("(1.000000) can0 123##1DEADBEEF", r, why)) << why;
  EXPECT_EQ(r.frame, make_fd_frame(0x123, bytes({0xDE, 0xAD, 0xBE, 0xEF})));
  ASSERT_TRUE(parse_candump_line("(1.000000) can0 123##5", r, why)) << why;  // FDF|BRS, empty
  EXPECT_TRUE(r.frame.fd && r.frame.brs && r.frame.len == 0);
  ASSERT_TRUE(parse_candump_line("(1.000000) can0 1abcdef0#de.ad.be.ef R", r, why)) << why;
  EXPECT_TRUE(r.frame.extended);
  EXPECT_EQ(r.frame.id, 0x1ABCDEF0u);
  EXPECT_EQ(r.frame.len, 4);
  ASSERT_TRUE(parse_candump_line("(1.000000) can0 123#R", r, why)) << why;
  EXPECT_TRUE(r.frame.rtr);
  ASSERT_TRUE(parse_candump_line("(1.000000) can0 20000080#0000000000000000", r, why)) << why;
  EXPECT_TRUE(r.frame.error);
  EXPECT_EQ(r.frame.id, 0x80u);
  ASSERT_TRUE(parse_candump_line("(1.000000) can0 123#1122334455667788_C", r, why)) << why;
  EXPECT_EQ(r.frame.len, 8);
  ASSERT_TRUE(parse_candump_line("(1.000000) can0 123#", r, why)) << why;
  EXPECT_EQ(r.frame.len, 0);
}

TEST(DriversCandump, RejectsMalformedFrames) {
  const std::pair<const char*, const char*> bad[] = {
      {"1699999999.123456) vcan0 123#00", "expected '('"},
      {"(1699999999.123456 vcan0 123#00", "not closed"},
      {"(1699999999.12345) vcan0 123#00", "6 digits"},
      {"(16999x9999.123456) vcan0 123#00", "non-digit"},
      {"(1.000000) vcan0", "interface frame"},
      {"(1.000000) vcan0 12#00", "3 (11-bit) or 8 (29-bit)"},
      {"(1.000000) vcan0 800#00", "above 7FF"},
      {"(1.000000) vcan0 G23#00", "bad hex in CAN ID"},
      {"(1.000000) vcan0 123-00", "no '#'"},
      {"(1.000000) vcan0 123#0", "odd number"},
      {"(1.000000) vcan0 123#0G", "bad data hex"},
      {"(1.000000) vcan0 123#112233445566778899", "more than 8"},
      {"(1.000000) vcan0 123##1" "00112233445566778899AABBCC", "CAN FD length 13"},
      {"(1.000000) vcan0 123##", "flags hex digit"},
      {"(1.000000) vcan0 123#R9", "remote request length"},
      {"(1.000000) vcan0 123#00 extra", "unexpected text"},
      {"(1.000000) vcan0 123#1122_9", "DLC suffix only follows 8"},
      {"(1.000000) vcan0 A0000000#00", "error frame ID with EFF/RTR"},
      {"(1.000000) vcan0 60000001#00", "error frame ID with EFF/RTR"},
      {"(1.000000) vcan0 20000004##100", "error frames are not CAN FD"},
  };
  for (const auto& [line, want] : bad) {
    LogRecord r;
    std::string why;
    EXPECT_FALSE(parse_candump_line(line, r, why)) << line;
    EXPECT_NE(why.find(want), std::string::npos) << line << " -> " << why;
  }
}

TEST(DriversCandump, WriterReaderRoundTripOfProjectFrames) {
  const FrameCodec codec;
  std::ostringstream os;
  std::vector<LogRecord> written;
  {
    CandumpWriter w(os, 1);
    CanFrame f;
    const Message msgs[] = {sample(), drive(), status(), params(), angle(), command()};
    std::int64_t t = 1700000000000000;
    for (int rep = 0; rep < 50; ++rep)
      for (const auto& m : msgs) {
        ASSERT_EQ(codec.encode(m, f), CodecStatus::Ok);
        LogRecord r{t += 37, "vcan0", f};
        ASSERT_TRUE(w.write(r));
        written.push_back(r);
      }
    EXPECT_EQ(w.lines(), 300u);
  }
  std::istringstream is(os.str());
  const LogReadResult res = read_candump(is);
  ASSERT_TRUE(res.ok()) << res.errors.front().message;
  ASSERT_EQ(res.records.size(), written.size());
  for (std::size_t i = 0; i < written.size(); ++i) {
    EXPECT_EQ(res.records[i].time_us, written[i].time_us);
    EXPECT_EQ(res.records[i].frame, written[i].frame);
    Message m;
    EXPECT_EQ(codec.decode(res.records[i].frame, m), CodecStatus::Ok);
  }
}

TEST(DriversCandump, ReaderReportsLineNumbersAndKeepsGoodFrames) {
  std::istringstream is(
      "(1.000001) vcan0 123#01\n"
      "\n"
      "(1.000002) vcan0 123#0G\r\n"
      "(1.000003) vcan0 124##1DEADBEEF\r\n"
      "garbage\n"
      "(1.000004) vcan0 125#02\n"
      "(1.000005) vcan0 126##1DEADB");  // truncated final line (odd digits, no newline)
  const LogReadResult res = read_candump(is);
  EXPECT_EQ(res.lines, 7u);
  ASSERT_EQ(res.records.size(), 3u);
  EXPECT_EQ(res.records[0].frame.id, 0x123u);
  EXPECT_EQ(res.records[1].frame.id, 0x124u);
  EXPECT_EQ(res.records[2].frame.id, 0x125u);
  ASSERT_EQ(res.errors.size(), 3u);
  EXPECT_EQ(res.errors[0].line, 3u);
  EXPECT_NE(res.errors[0].message.find("line 3: bad data hex"), std::string::npos)
      << res.errors[0].message;
  EXPECT_EQ(res.errors[1].line, 5u);
  EXPECT_EQ(res.errors[2].line, 7u);
  EXPECT_NE(res.errors[2].message.find("line 7: truncated final line"), std::string::npos)
      << res.errors[2].message;

  // a final line without newline that parses is kept
  std::istringstream ok("(1.000001) vcan0 123#01");
  EXPECT_EQ(read_candump(ok).records.size(), 1u);
  const LogReadResult missing = read_candump_file("/nonexistent/x.log");
  ASSERT_EQ(missing.errors.size(), 1u);
  EXPECT_NE(missing.errors[0].message.find("cannot open"), std::string::npos);
}
