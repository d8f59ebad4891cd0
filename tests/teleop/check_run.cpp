// duet-check-run RUN_DIR: checks a duet-teleop run folder from its logs
// alone (tests/teleop/run_checker.hpp has the rules; it includes nothing of
// the controller). Prints one line per violation (episode, time, arm, joint,
// value, limit) and a summary.
// Exit codes: 0 every rule holds; 1 violations; 2 the folder could not be
// checked (missing or malformed files, bad usage).
#include <exception>
#include <iostream>
#include <string_view>

#include <teleop/run_checker.hpp>

int main(int argc, char** argv) {
  if (argc != 2 || std::string_view(argv[1]) == "--help" || std::string_view(argv[1]) == "-h") {
    std::cerr << "usage: duet-check-run RUN_DIR\n"
                 "  checks every episode folder of a duet-teleop run against run.json's limits;\n"
                 "  exit 0: ok, 1: violations, 2: the folder could not be checked\n";
    return 2;
  }
  try {
    const duet::check::CheckReport report = duet::check::check_run(argv[1]);
    duet::check::print(std::cout, report);
    return duet::check::exit_code(report);
  } catch (const std::exception& e) {
    std::cerr << "duet-check-run: " << e.what() << '\n';
    return 2;
  }
}
