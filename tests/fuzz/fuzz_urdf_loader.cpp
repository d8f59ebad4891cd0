// libFuzzer target for the URDF loader: any text either yields a chain whose
// kinematics are finite at q = 0, or a typed error — never a crash, a leak,
// undefined behaviour or an exception.

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

#include <console_bridge/console.h>

#include <duet/duet.hpp>

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  // urdfdom logs every rejected file; that is noise at a million inputs.
  console_bridge::setLogLevel(console_bridge::CONSOLE_BRIDGE_LOG_NONE);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* bytes, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(bytes), size);
  auto description = duet::UrdfDescription::from_string(text, "fuzz");
  if (!description) {
    if (description.error().what().empty()) std::abort();
    return 0;
  }
  const std::string root = description->root_link();
  for (const std::string& tip : description->link_names()) {
    auto chain = description->chain(root, tip);
    if (!chain) continue;
    duet::DynamicData data(*chain);
    duet::compute_tool_jacobian(*chain, data, Eigen::VectorXd::Zero(chain->dofs()));
    duet::update_link_frames(*chain, data);
    // Every number was checked finite and every transform rigid on the way in.
    if (!data.base_T_tool.matrix().allFinite() || !data.base_J_tool.allFinite()) std::abort();
    if (!std::isfinite(duet::manipulability(data))) std::abort();
  }
  return 0;
}
