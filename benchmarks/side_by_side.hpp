#pragma once
// Latency statistics for functions measured side by side: batches of calls
// of each contender alternate in one loop, so machine noise hits them alike.
// A batch is timed as a whole (a clock read costs about as much as one FK),
// so "p99" is the 99th percentile of per-call time over batches.
//
// stdout belongs to Google Benchmark (--benchmark_format=json must stay one
// valid JSON document); the side-by-side tables and every other line go to
// stderr.

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <functional>
#include <string>
#include <vector>

#include <benchmark/benchmark.h>

namespace duet::bench {

struct Stats {
  double mean_ns = 0, median_ns = 0, p99_ns = 0, max_ns = 0;
};

inline Stats summarise(std::vector<double> per_call_ns) {
  std::sort(per_call_ns.begin(), per_call_ns.end());
  Stats s;
  for (double v : per_call_ns) s.mean_ns += v;
  s.mean_ns /= static_cast<double>(per_call_ns.size());
  auto at = [&](double quantile) {
    return per_call_ns[std::min(per_call_ns.size() - 1,
                                static_cast<std::size_t>(quantile * static_cast<double>(per_call_ns.size())))];
  };
  s.median_ns = at(0.5);
  s.p99_ns = at(0.99);
  s.max_ns = per_call_ns.back();
  return s;
}

/// Each contender is called as f(i) for input i in [0, inputs); returns one
/// Stats per contender.
inline std::vector<Stats> side_by_side(const std::vector<std::function<void(int)>>& contenders,
                                       int inputs, int batch, int batches) {
  using clock = std::chrono::steady_clock;
  std::vector<std::vector<double>> samples(contenders.size());
  for (auto& s : samples) s.reserve(static_cast<std::size_t>(batches));
  int next = 0;
  for (int b = 0; b < batches; ++b) {
    const int first = next;
    for (std::size_t c = 0; c < contenders.size(); ++c) {
      const auto start = clock::now();
      for (int k = 0; k < batch; ++k) contenders[c]((first + k) % inputs);
      const auto stop = clock::now();
      samples[c].push_back(std::chrono::duration<double, std::nano>(stop - start).count() / batch);
    }
    next = (first + batch) % inputs;
  }
  std::vector<Stats> out;
  for (auto& s : samples) out.push_back(summarise(std::move(s)));
  return out;
}

/// Google Benchmark's own main, run before a binary prints its tables;
/// false on an argument it does not know.
inline bool run_registered_benchmarks(int& argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return false;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return true;
}

inline void print_row(const std::string& name, const Stats& s) {
  std::fprintf(stderr, "%-22s mean %8.1f ns, median %8.1f ns, p99 %8.1f ns, max %9.1f ns\n", name.c_str(),
              s.mean_ns, s.median_ns, s.p99_ns, s.max_ns);
}

inline void print_ratio(const std::string& what, const Stats& duet, const Stats& peer) {
  std::fprintf(stderr, "%-22s KDL/duet: mean %.1fx, median %.1fx, p99 %.1fx\n", what.c_str(),
              peer.mean_ns / duet.mean_ns, peer.median_ns / duet.median_ns, peer.p99_ns / duet.p99_ns);
}

}  // namespace duet::bench
