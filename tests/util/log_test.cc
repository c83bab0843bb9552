#include "util/log.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdlib>
#include <string>
#include <thread>
#include <utility>
#include <vector>

namespace mvhr {
namespace {

using ::testing::ElementsAre;
using ::testing::MatchesRegex;
using ::testing::Pair;

// Captures every message while alive.
struct Capture {
  std::vector<std::pair<LogLevel, std::string>> lines;
  ScopedLogSink sink{[this](LogLevel level, std::string_view msg) { lines.emplace_back(level, std::string(msg)); }};
};

TEST(LogLevel, ToFromString) {
  for (LogLevel l : {LogLevel::kDebug, LogLevel::kInfo, LogLevel::kWarn, LogLevel::kError}) {
    LogLevel back = LogLevel::kError;
    ASSERT_TRUE(from_string(to_string(l), back)) << to_string(l);
    EXPECT_EQ(back, l);
  }
  LogLevel l = LogLevel::kDebug;
  EXPECT_TRUE(from_string("WARNING", l));
  EXPECT_EQ(l, LogLevel::kWarn);
  EXPECT_TRUE(from_string("Error", l));
  EXPECT_EQ(l, LogLevel::kError);
  EXPECT_FALSE(from_string("loud", l));
  EXPECT_EQ(l, LogLevel::kError);  // unchanged on failure
}

TEST(Log, SinkReceivesMessagesAtOrAboveLevel) {
  ScopedLogLevel level(LogLevel::kInfo);
  Capture cap;
  const int x = 42;
  MVHR_LOG(DEBUG) << "hidden";
  MVHR_LOG(INFO) << "x=" << x;
  MVHR_LOG(WARN) << "careful";
  MVHR_LOG(WARNING) << "also careful";
  MVHR_LOG(ERROR) << "bad " << 1.5;
  log_message(LogLevel::kInfo, "plain");
  EXPECT_THAT(cap.lines, ElementsAre(Pair(LogLevel::kInfo, "x=42"), Pair(LogLevel::kWarn, "careful"),
                                     Pair(LogLevel::kWarn, "also careful"), Pair(LogLevel::kError, "bad 1.5"),
                                     Pair(LogLevel::kInfo, "plain")));
}

TEST(Log, DisabledStatementsDoNotEvaluateTheirArguments) {
  ScopedLogLevel level(LogLevel::kWarn);
  Capture cap;
  int calls = 0;
  auto expensive = [&] {
    ++calls;
    return 1;
  };
  MVHR_LOG(INFO) << expensive();
  MVHR_LOG(DEBUG) << expensive();
  EXPECT_EQ(calls, 0);
  MVHR_LOG(ERROR) << expensive();
  EXPECT_EQ(calls, 1);
  EXPECT_EQ(cap.lines.size(), 1u);
}

TEST(Log, MacroIsASingleStatement) {
  ScopedLogLevel level(LogLevel::kInfo);
  Capture cap;
  bool flag = false;
  // Must bind the else to the outer if (no dangling-else surprise).
  if (flag)
    MVHR_LOG(INFO) << "then";
  else
    MVHR_LOG(INFO) << "else";
  EXPECT_THAT(cap.lines, ElementsAre(Pair(LogLevel::kInfo, "else")));
}

TEST(Log, ScopedSinkAndLevelRestore) {
  const LogLevel before = log_level();
  {
    ScopedLogLevel level(LogLevel::kError);
    EXPECT_EQ(log_level(), LogLevel::kError);
    EXPECT_FALSE(log_enabled(LogLevel::kWarn));
    EXPECT_TRUE(log_enabled(LogLevel::kError));
  }
  EXPECT_EQ(log_level(), before);

  ScopedLogLevel level(LogLevel::kInfo);
  Capture outer;
  {
    Capture inner;
    MVHR_LOG(INFO) << "to inner";
    EXPECT_EQ(inner.lines.size(), 1u);
  }
  MVHR_LOG(INFO) << "to outer";
  EXPECT_THAT(outer.lines, ElementsAre(Pair(LogLevel::kInfo, "to outer")));
}

TEST(Log, FormatLine) {
  EXPECT_THAT(format_log_line(LogLevel::kInfo, "hello"),
              MatchesRegex("\\[I [0-9][0-9]:[0-9][0-9]:[0-9][0-9]\\] hello"));
  EXPECT_THAT(format_log_line(LogLevel::kWarn, "w"), MatchesRegex("\\[W .*\\] w"));
  EXPECT_THAT(format_log_line(LogLevel::kError, "e"), MatchesRegex("\\[E .*\\] e"));
  EXPECT_THAT(format_log_line(LogLevel::kDebug, "d"), MatchesRegex("\\[D .*\\] d"));
}

TEST(Log, ConcurrentMessagesAreSerialised) {
  ScopedLogLevel level(LogLevel::kInfo);
  // The capturing sink is not thread-safe itself: the log mutex must serialise the calls.
  Capture cap;
  constexpr int kThreads = 4, kPerThread = 500;
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([t] {
      for (int i = 0; i < kPerThread; ++i) MVHR_LOG(INFO) << "thread " << t << " message " << i;
    });
  }
  for (auto& th : threads) th.join();
  EXPECT_EQ(cap.lines.size(), static_cast<std::size_t>(kThreads * kPerThread));
}

TEST(Log, LevelFromEnvironment) {
  const LogLevel before = log_level();
  ::setenv("MVHR_LOG_LEVEL", "error", 1);
  detail::g_min_log_level.store(detail::kLogLevelUnset);
  EXPECT_EQ(log_level(), LogLevel::kError);

  {
    // An invalid value falls back to info and says so.
    Capture cap;
    ::setenv("MVHR_LOG_LEVEL", "chatty", 1);
    detail::g_min_log_level.store(detail::kLogLevelUnset);
    EXPECT_EQ(log_level(), LogLevel::kInfo);
    ASSERT_EQ(cap.lines.size(), 1u);
    EXPECT_THAT(cap.lines[0].second, ::testing::HasSubstr("MVHR_LOG_LEVEL='chatty'"));
  }
  ::unsetenv("MVHR_LOG_LEVEL");
  set_log_level(before);
}

}  // namespace
}  // namespace mvhr
