// Instantiates duet's public templates the way a teleop stack would, so that
// every warning the strict set can raise in duet's headers is raised here.
// Compiled only (an object library): nothing runs.

#include <chrono>

#include <duet/control/operator_input.hpp>
#include <duet/control/teleop_mapping.hpp>
#include <duet/duet.hpp>

namespace {

template <int N>
void kinematics_and_solvers(const duet::Chain<N>& chain, const typename duet::Chain<N>::JointVector& q,
                            const Eigen::Isometry3d& target) {
  duet::KinematicsData<N> data(chain);
  duet::compute_tool_jacobian(chain, data, q);
  duet::update_link_frames(chain, data);
  (void)duet::tool_jacobian_in_tool_frame(data);
  (void)duet::manipulability(data);
  auto ik = duet::LevenbergMarquardt<N, duet::damping::Adaptive>::create(chain, duet::IkConfig{});
  if (ik) (void)ik->solve(target, q);
  duet::LevenbergMarquardt<N, duet::damping::Chan> ik_chan(chain);
  (void)ik_chan.solve(target, q);
  auto rrmc = duet::ResolvedRate<N>::create(chain, duet::ResolvedRateConfig{});
  duet::ResolvedRateResult<N> step;
  if (rrmc) (void)rrmc->step(q, target, step);
  auto limits = duet::make_rate_limits(chain, duet::RateLimiterConfig{});
  if (!limits) return;
  auto limiter = duet::RateLimiter<N>::create(*limits, 1e-3);
  if (!limiter) return;
  (void)limiter->reset(q);
  typename duet::Chain<N>::JointVector out = q;
  (void)limiter->limit(q, out);
  (void)limiter->set_limits(*limits);
  auto stop = duet::StopProfile<N>::create(*limits, 1e-3);
  if (stop) {
    stop->start(*limiter);
    (void)stop->tick(out);
  }
  auto cap = duet::ToolSpeedCap::create(0.25, 1.0);
  if (cap) (void)cap->apply(data.base_J_tool, out);
}

void safety_and_time() {
  using Clock = std::chrono::steady_clock;
  const auto now = Clock::now();
  auto device = duet::EnablingDevice::create({});
  auto fsm = duet::DeadManFsm<Clock>::create({});
  if (!device || !fsm) return;
  fsm->enable_device(device->update(0.7));
  fsm->robot_state_received(now);
  (void)fsm->heartbeat(now);
  (void)fsm->update(now, true);
  (void)fsm->why_not_enabled();
  auto validator = duet::PoseCommandValidator<Clock>::create({});
  if (validator) (void)validator->check(now, Eigen::Isometry3d::Identity(), now);
  auto joints = duet::TimestampBuffer<Eigen::Matrix<double, 7, 1>, 64, Clock>::create({});
  if (joints) {
    (void)joints->insert(now, Eigen::Matrix<double, 7, 1>::Zero(), now);
    (void)joints->lookup(now);
  }
  duet::TimestampBuffer<duet::OperatorSample, 32, Clock> operators;
  (void)operators.insert(now, duet::OperatorSample{}, now);
  (void)operators.lookup(now);
  duet::SpscQueue<double, 16> queue;
  double x = 0.0;
  (void)queue.try_push(1.0);
  (void)queue.try_pop(x);
  auto mapping = duet::TeleopMapping::create({});
  if (mapping) {
    mapping->engage(Eigen::Isometry3d::Identity(), Eigen::Isometry3d::Identity());
    (void)mapping->root_T_target(Eigen::Isometry3d::Identity());
  }
}

void collision(const duet::UrdfDescription& description) {
  auto robot = duet::load_dual_arm<7>(description, "left_base_link", "left_tool_frame", "right_base_link",
                                      "right_tool_frame");
  if (!robot) return;
  auto model = duet::CollisionModel::build(description, *robot, duet::AllowedCollisions{});
  if (!model) return;
  auto damper = duet::SelfCollisionDamper<7>::create(*model, 7, duet::SelfCollisionConfig{});
  if (!damper) return;
  duet::CollisionData data = damper->make_data(*model);
  duet::KinematicsData<7> left(robot->left), right(robot->right);
  duet::place_geometries(*model, data, *robot, left, right);
  (void)duet::compute_distances(*model, data);
  Eigen::Matrix<double, 14, 1> qd = Eigen::Matrix<double, 14, 1>::Zero();
  (void)damper->apply(*model, data, *robot, left, right, qd, 1e-3);
}

void perception() {
  using namespace duet::perception;
  PointCloud lidar_cloud, base_cloud, voxels;
  lidar_cloud.push_back(Eigen::Vector3f(1.0f, 0.0f, 0.0f));
  (void)append_transformed(lidar_cloud, Eigen::Isometry3d::Identity(), base_cloud);
  ImageRgb8 image{4, 2, std::vector<Rgb8>(8)};
  (void)colourise_equirect(base_cloud, Eigen::Isometry3d::Identity(), image, ColouriseConfig{});
  (void)voxel_downsample(base_cloud, VoxelGridConfig{}, voxels);
  auto K = PinholeIntrinsics::create(100.0, 100.0, 2.0, 1.0, 4, 2);
  if (K) (void)depth_to_cloud(DepthImage{4, 2, std::vector<float>(8, 1.0f)}, image, *K, 0.1, 10.0, voxels);
  using Clock = std::chrono::steady_clock;
  duet::TimestampBuffer<Eigen::Matrix<double, 7, 1>, 64, Clock> left, right;
  StampedCloud<Clock> stamped{Clock::now(), voxels};
  (void)arms_at(left, right, stamped.capture_time).found();
}

}  // namespace

void duet_strict_consumer(const char* urdf) {
  auto description = duet::UrdfDescription::from_file(urdf);
  if (!description) return;
  if (auto chain = description->chain<7>("base_link", "tool_frame"))
    kinematics_and_solvers(*chain, duet::Gen3Chain::JointVector::Zero(), Eigen::Isometry3d::Identity());
  if (auto chain = description->chain<Eigen::Dynamic>("base_link", "tool_frame"))
    kinematics_and_solvers(*chain, Eigen::VectorXd::Zero(chain->dofs()), Eigen::Isometry3d::Identity());
  safety_and_time();
  collision(*description);
  perception();
}
