#pragma once
/// @file
/// duet's one contract layer. A violated precondition is a programming error
/// (a q of the wrong size for a dynamic chain, a Data built for another
/// model): it prints where and stops the process. The check never vanishes in
/// release builds, because a silently wrong joint command is worse than a
/// crash that the watchdog of the driver turns into a brake.

#include <cstdio>
#include <cstdlib>

namespace duet::detail {

[[noreturn]] inline void contract_violation(const char* condition, const char* what,
                                            const char* file, int line) noexcept {
  std::fprintf(stderr, "duet: precondition failed at %s:%d: %s (%s)\n", file, line, what,
               condition);
  std::abort();
}

}  // namespace duet::detail

/// Always-on precondition check: `DUET_EXPECTS(q.size() == chain.dofs(), "q has one entry per joint")`.
#define DUET_EXPECTS(condition, what)                                                   \
  ((condition) ? static_cast<void>(0)                                                   \
               : ::duet::detail::contract_violation(#condition, what, __FILE__, __LINE__))
