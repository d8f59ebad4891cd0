#pragma once
// Files the tests read, with paths fixed at configure time.

#include <string>

namespace duet::test {

inline std::string robot_file(const std::string& name) { return std::string(DUET_ROBOTS_DIR) + "/" + name; }

}  // namespace duet::test
