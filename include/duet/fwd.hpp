#pragma once
/// @file
/// Forward declarations and the default aliases of duet.

#include <Eigen/Core>

namespace duet {

// The defaults of the templates live here, once.
template <int N = Eigen::Dynamic>
class Chain;
template <int N = Eigen::Dynamic>
struct KinematicsData;
template <int N = 7>
struct DualArmModel;

/// The Kinova Gen3 7-DoF, duet's reference arm.
using Gen3Chain = Chain<7>;
using Gen3Data = KinematicsData<7>;
/// A chain whose joint count is known only at run time.
using DynamicChain = Chain<Eigen::Dynamic>;
using DynamicData = KinematicsData<Eigen::Dynamic>;

}  // namespace duet
