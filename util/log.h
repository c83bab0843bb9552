// Logging: levels, a global minimum level (env MVHR_LOG_LEVEL), a replaceable sink, and MVHR_LOG(INFO) << ... macros.
#pragma once

#include <atomic>
#include <functional>
#include <sstream>
#include <string>
#include <string_view>
#include <utility>

namespace mvhr {

enum class LogLevel : int { kDebug = 0, kInfo = 1, kWarn = 2, kError = 3 };

std::string_view to_string(LogLevel level);  // "debug" | "info" | "warn" | "error"
// Accepts the names above in any case, plus "warning". Returns false (and leaves `out`) for anything else.
bool from_string(std::string_view text, LogLevel& out);

// A sink receives every message at or above the minimum level, one call per message, without a trailing newline.
// Calls are serialised by a mutex, so a sink need not be thread-safe (it must not log itself).
using LogSink = std::function<void(LogLevel, std::string_view)>;

// The minimum level. Initially read from env MVHR_LOG_LEVEL (debug|info|warn|error; default info).
LogLevel log_level();
void set_log_level(LogLevel level);
inline bool log_enabled(LogLevel level);

// Replaces the sink and returns the previous one. An empty function restores the default sink.
LogSink set_log_sink(LogSink sink);
// The default sink: writes format_log_line(...) + '\n' to stderr (clearing a Progress status line first).
void default_log_sink(LogLevel level, std::string_view message);
// "[I 12:34:56] message" with the local wall-clock time.
std::string format_log_line(LogLevel level, std::string_view message);

// Sends `message` to the sink if `level` is enabled. The function form of MVHR_LOG.
void log_message(LogLevel level, std::string_view message);

// Installs a sink for the lifetime of the object (tests: capture messages), restoring the previous one after.
class ScopedLogSink {
 public:
  explicit ScopedLogSink(LogSink sink) : previous_(set_log_sink(std::move(sink))) {}
  ~ScopedLogSink() { set_log_sink(std::move(previous_)); }
  ScopedLogSink(const ScopedLogSink&) = delete;
  ScopedLogSink& operator=(const ScopedLogSink&) = delete;

 private:
  LogSink previous_;
};

// Sets the minimum level for the lifetime of the object, restoring the previous one after.
class ScopedLogLevel {
 public:
  explicit ScopedLogLevel(LogLevel level) : previous_(log_level()) { set_log_level(level); }
  ~ScopedLogLevel() { set_log_level(previous_); }
  ScopedLogLevel(const ScopedLogLevel&) = delete;
  ScopedLogLevel& operator=(const ScopedLogLevel&) = delete;

 private:
  LogLevel previous_;
};

namespace detail {
inline constexpr int kLogLevelUnset = -1;
extern constinit std::atomic<int> g_min_log_level;  // kLogLevelUnset until first use
int init_log_level_from_env();

// Terminal status line (used by Progress on a TTY): written to stderr under the log mutex; the default sink clears
// it before printing a message so log lines and the status line do not mix. `final` ends the line with '\n'.
void write_status_line(std::string_view text, bool final);

inline constexpr LogLevel kLogDEBUG = LogLevel::kDebug;
inline constexpr LogLevel kLogINFO = LogLevel::kInfo;
inline constexpr LogLevel kLogWARN = LogLevel::kWarn;
inline constexpr LogLevel kLogWARNING = LogLevel::kWarn;
inline constexpr LogLevel kLogERROR = LogLevel::kError;

// Collects one message and sends it to the sink when destroyed (at the end of the MVHR_LOG statement).
class LogMessage {
 public:
  explicit LogMessage(LogLevel level) : level_(level) {}
  ~LogMessage() { log_message(level_, stream_.view()); }
  LogMessage(const LogMessage&) = delete;
  LogMessage& operator=(const LogMessage&) = delete;
  std::ostringstream& stream() { return stream_; }

 private:
  LogLevel level_;
  std::ostringstream stream_;
};

// Turns the stream expression into void so it fits the ?: in MVHR_LOG ('&' binds looser than '<<').
struct LogVoidify {
  void operator&(std::ostream&) {}
};
}  // namespace detail

inline bool log_enabled(LogLevel level) {
  int min = detail::g_min_log_level.load(std::memory_order_relaxed);
  if (min == detail::kLogLevelUnset) min = detail::init_log_level_from_env();
  return static_cast<int>(level) >= min;
}

}  // namespace mvhr

// MVHR_LOG(INFO) << "x=" << x;  Severities: DEBUG, INFO, WARN (or WARNING), ERROR. Below the minimum level the
// stream expression is not evaluated at all.
#define MVHR_LOG(severity)                             \
  !::mvhr::log_enabled(::mvhr::detail::kLog##severity) \
      ? (void)0                                        \
      : ::mvhr::detail::LogVoidify() & ::mvhr::detail::LogMessage(::mvhr::detail::kLog##severity).stream()
