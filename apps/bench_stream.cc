// mvhr bench stream: stage 3's prepared-scene cache and its streaming reader at a given number of scenes — one real
// prepared entry stored under N names, the stage's start (every entry's summary read) and an epoch of the loop's
// reads in a shuffled order; peak RSS, reads per second and the scenes held at once, as JSON.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <numeric>
#include <random>

#include "apps/args.h"
#include "apps/commands.h"
#include "train/prepared_cache.h"
#include "util/atomic_file.h"
#include "util/memory.h"

namespace mvhr::cli {

int bench_stream(std::span<const std::string> args) {
  ArgParser p("mvhr bench stream",
              "Stage 3's prepared scenes streamed at N scenes: the scene of one prepared entry (a\n"
              "<prepared dir>/<key>/<scene>.scene file of a stage-3 run) is stored under N names in a cache of its\n"
              "own, then read as the stage reads it: every entry's summary (the stage's start), then --uses scenes\n"
              "in shuffled epochs through the streaming reader with its read-ahead. Peak RSS is measured from the\n"
              "start on (the entries written before it), with N summaries held as the stage holds them.");
  p.option("entry", "FILE", "a prepared entry (<dir>/<key>/<scene>.scene)")
      .option("scenes", "N", "how many scenes the cache holds", "20000")
      .option("uses", "M", "scenes the loop reads (0 = one epoch: N)", "0")
      .option("read-ahead", "K", "prepared.read_ahead", "8")
      .option("batch", "B", "train.batch_size (the reader holds read_ahead + batch + 1 scenes)", "4")
      .option("dir", "DIR", "where the bench cache goes (kept; default: a temporary folder, removed)")
      .option("out", "FILE", "also write the JSON here");
  const ParsedArgs a = p.parse(args);
  if (a.help_requested()) return print_help(p);
  if (!a.has("entry")) throw UsageError("--entry FILE is required");
  const long long n = a.get_int("scenes"), uses_arg = a.get_int("uses"), read_ahead = a.get_int("read-ahead"),
                  batch = a.get_int("batch");
  if (n < 1 || uses_arg < 0 || read_ahead < 1 || batch < 1)
    throw UsageError("--scenes >= 1, --uses >= 0, --read-ahead >= 1, --batch >= 1");
  namespace fs = std::filesystem;
  const fs::path entry(a.get("entry"));
  if (entry.extension() != ".scene" || !fs::is_regular_file(entry))
    throw UsageError("--entry " + entry.string() + ": expected a prepared entry file <dir>/<key>/<scene>.scene");
  const bool temp = !a.has("dir");
  const std::string root =
      temp ? (fs::temp_directory_path() / ("mvhr_bench_stream_" + std::to_string(::getpid()))).string() : a.get("dir");
  struct Cleanup {  // the temporary folder goes on every way out
    std::string dir;
    ~Cleanup() {
      std::error_code ec;
      if (!dir.empty()) fs::remove_all(dir, ec);
    }
  } cleanup{temp ? root : std::string()};
  // The entry is read from a copy: the cache removes an entry it cannot read, and this one is the user's.
  const std::string key = entry.parent_path().filename().string(), scene_name = entry.stem().string();
  fs::create_directories(root + "/source/" + key);
  fs::copy_file(entry, root + "/source/" + key + "/" + entry.filename().string(), fs::copy_options::overwrite_existing);
  const train::PreparedCache source(root + "/source", key);
  const std::optional<train::PreparedSummary> summary = source.summary(scene_name);
  std::optional<train::Stage3Scene> scene = source.load(scene_name);
  if (!summary || !scene)
    throw std::runtime_error(entry.string() + ": not a prepared entry this build reads (see the warning above)");
  using clock = std::chrono::steady_clock;
  auto secs = [](clock::time_point t0) { return std::chrono::duration<double>(clock::now() - t0).count(); };
  const train::PreparedCache cache(root, "bench");
  std::vector<std::string> names(static_cast<std::size_t>(n));
  for (long long k = 0; k < n; ++k) {
    char name[32];
    std::snprintf(name, sizeof name, "s%07lld", k);
    names[std::size_t(k)] = name;
  }
  auto t0 = clock::now();
  for (const std::string& name : names)
    if (!fs::exists(cache.path(name))) cache.store(name, *scene, *summary);
  const double write_s = secs(t0);
  const std::uintmax_t entry_bytes = fs::file_size(cache.path(names[0]));
  scene.reset();
  reset_peak_rss();
  // The stage's start: every summary, held.
  t0 = clock::now();
  std::vector<train::PreparedSummary> summaries;
  summaries.reserve(names.size());
  for (const std::string& name : names) {
    std::optional<train::PreparedSummary> s = cache.summary(name);
    if (!s) throw std::runtime_error(cache.path(name) + ": unreadable just after it was written");
    summaries.push_back(std::move(*s));
  }
  const double start_s = secs(t0);
  // The loop: shuffled epochs, each scene asked for with the next read_ahead ones, as stage 3 does.
  const long long uses = uses_arg > 0 ? uses_arg : n;
  std::vector<int> order;
  std::mt19937 rng(0);
  while ((long long)order.size() < uses + read_ahead) {
    std::vector<int> epoch(static_cast<std::size_t>(n));
    std::iota(epoch.begin(), epoch.end(), 0);
    std::shuffle(epoch.begin(), epoch.end(), rng);
    order.insert(order.end(), epoch.begin(), epoch.end());
  }
  double checksum = 0, loop_s = 0;
  std::size_t reads = 0, resident = 0;
  {  // the reader (and its worker thread) ends before the cache folder may be removed
    train::StreamedScenes streamed(cache, names, std::size_t(read_ahead + batch + 1));
    t0 = clock::now();
    for (long long u = 0; u < uses; ++u) {
      const std::vector<int> ahead(order.begin() + u, order.begin() + u + read_ahead + 1);
      streamed.read_ahead(ahead);
      const std::shared_ptr<const train::Stage3Scene> s = streamed.get(order[std::size_t(u)]);
      checksum += s->ft.numel() > 0 ? double(s->ft[0]) : 0.0;
    }
    loop_s = secs(t0);
    reads = streamed.reads(), resident = streamed.peak_resident();
  }
  nlohmann::json j = {{"scenes", n},
                      {"entry_bytes", entry_bytes},
                      {"cache_bytes", entry_bytes * std::uintmax_t(n)},
                      {"write_s", write_s},
                      {"start_s", start_s},
                      {"uses", uses},
                      {"reads", reads},
                      {"reads_per_s", loop_s > 0 ? double(uses) / loop_s : 0.0},
                      {"peak_resident_scenes", resident},
                      {"peak_rss_mb", peak_rss_mb()},
                      {"checksum", checksum}};
  const std::string text = j.dump(1);
  if (auto out = a.get_optional("out")) write_file_atomic(*out, text + "\n");
  std::cout << text << std::endl;
  return 0;
}

}  // namespace mvhr::cli
