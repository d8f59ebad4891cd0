// duet-check-run [--config FILE] RUN_DIR: checks a duet-teleop run folder
// from its logs alone, against the limits of the lab (its config JSON and
// URDF), derived here; tests/teleop/run_checker.hpp has the rules and
// includes nothing of the controller. The lab's config is run.json's
// config_path (relative to the current folder, or absolute) unless --config
// names one. Prints one line per violation (episode, time, arm, joint,
// value, limit) and a summary.
// Exit codes: 0 every rule holds; 1 violations; 2 the folder could not be
// checked (missing or malformed files, a lab that cannot be read, run.json's
// limits disagreeing with the lab's, bad usage).
#include <exception>
#include <filesystem>
#include <iostream>
#include <optional>
#include <string_view>

#include <teleop/run_checker.hpp>

namespace {

int usage() {
  std::cerr << "usage: duet-check-run [--config FILE] RUN_DIR\n"
               "  checks every episode folder of a duet-teleop run against the limits of the lab\n"
               "  (FILE, default run.json's config_path: the config JSON and the URDF it names);\n"
               "  exit 0: ok, 1: violations, 2: the folder could not be checked\n";
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  std::optional<std::filesystem::path> run, config;
  for (int i = 1; i < argc; ++i) {
    const std::string_view arg(argv[i]);
    if (arg == "--help" || arg == "-h") return usage();
    if (arg == "--config") {
      if (i + 1 >= argc || config) return usage();
      config = argv[++i];
    } else if (arg.starts_with("-") || run) {
      return usage();
    } else {
      run = argv[i];
    }
  }
  if (!run) return usage();
  try {
    const duet::check::CheckReport report = duet::check::check_run(*run, config);
    duet::check::print(std::cout, report);
    return duet::check::exit_code(report);
  } catch (const std::exception& e) {
    std::cerr << "duet-check-run: " << e.what() << '\n';
    return 2;
  }
}
