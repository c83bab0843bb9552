#include "util/log.h"

#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <mutex>

namespace mvhr {

namespace detail {
constinit std::atomic<int> g_min_log_level{kLogLevelUnset};
}  // namespace detail

namespace {

std::mutex& sink_mutex() {
  static std::mutex m;
  return m;
}

// Guarded by sink_mutex(). Empty means the default sink.
LogSink& current_sink() {
  static LogSink sink;
  return sink;
}

// Guarded by sink_mutex(): a status line is on screen without its '\n'.
bool g_status_line_active = false;

char level_letter(LogLevel level) {
  switch (level) {
    case LogLevel::kDebug:
      return 'D';
    case LogLevel::kInfo:
      return 'I';
    case LogLevel::kWarn:
      return 'W';
    case LogLevel::kError:
      return 'E';
  }
  return '?';
}

void write_stderr(std::string_view text) {
  std::fwrite(text.data(), 1, text.size(), stderr);
  std::fflush(stderr);
}

}  // namespace

std::string_view to_string(LogLevel level) {
  switch (level) {
    case LogLevel::kDebug:
      return "debug";
    case LogLevel::kInfo:
      return "info";
    case LogLevel::kWarn:
      return "warn";
    case LogLevel::kError:
      return "error";
  }
  return "?";
}

bool from_string(std::string_view text, LogLevel& out) {
  std::string lower(text);
  std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char c) { return std::tolower(c); });
  if (lower == "debug") {
    out = LogLevel::kDebug;
  } else if (lower == "info") {
    out = LogLevel::kInfo;
  } else if (lower == "warn" || lower == "warning") {
    out = LogLevel::kWarn;
  } else if (lower == "error") {
    out = LogLevel::kError;
  } else {
    return false;
  }
  return true;
}

int detail::init_log_level_from_env() {
  LogLevel level = LogLevel::kInfo;
  const char* env = std::getenv("MVHR_LOG_LEVEL");
  bool bad = env != nullptr && env[0] != '\0' && !from_string(env, level);
  int expected = kLogLevelUnset;
  // Only the first caller stores; a concurrent set_log_level wins over the environment.
  g_min_log_level.compare_exchange_strong(expected, static_cast<int>(level));
  if (bad) {
    log_message(LogLevel::kWarn,
                std::string("MVHR_LOG_LEVEL='") + env + "' is not one of debug, info, warn, error; using info");
  }
  return g_min_log_level.load(std::memory_order_relaxed);
}

LogLevel log_level() {
  int min = detail::g_min_log_level.load(std::memory_order_relaxed);
  if (min == detail::kLogLevelUnset) min = detail::init_log_level_from_env();
  return static_cast<LogLevel>(min);
}

void set_log_level(LogLevel level) { detail::g_min_log_level.store(static_cast<int>(level)); }

LogSink set_log_sink(LogSink sink) {
  std::lock_guard<std::mutex> lock(sink_mutex());
  LogSink previous = std::move(current_sink());
  current_sink() = std::move(sink);
  return previous;
}

std::string format_log_line(LogLevel level, std::string_view message) {
  std::time_t now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::tm local{};
  localtime_r(&now, &local);
  char stamp[32];
  std::snprintf(stamp, sizeof(stamp), "[%c %02d:%02d:%02d] ", level_letter(level), local.tm_hour, local.tm_min,
                local.tm_sec);
  std::string line(stamp);
  line.append(message);
  return line;
}

namespace {
// Called with sink_mutex() held; touches only stderr and the status-line flag.
void default_sink_locked(LogLevel level, std::string_view message) {
  std::string line;
  if (g_status_line_active) {
    line = "\r\033[K";
    g_status_line_active = false;
  }
  line += format_log_line(level, message);
  line += '\n';
  write_stderr(line);
}
}  // namespace

void default_log_sink(LogLevel level, std::string_view message) {
  std::lock_guard<std::mutex> lock(sink_mutex());
  default_sink_locked(level, message);
}

void log_message(LogLevel level, std::string_view message) {
  if (!log_enabled(level)) return;
  std::lock_guard<std::mutex> lock(sink_mutex());
  if (current_sink()) {
    current_sink()(level, message);
  } else {
    default_sink_locked(level, message);
  }
}

void detail::write_status_line(std::string_view text, bool final) {
  std::lock_guard<std::mutex> lock(sink_mutex());
  std::string line = "\r";
  line.append(text);
  line += "\033[K";
  if (final) line += '\n';
  g_status_line_active = !final;
  write_stderr(line);
}

}  // namespace mvhr
