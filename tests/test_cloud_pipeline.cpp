// The example rig's pipeline (examples/perception/cloud_pipeline.hpp) under
// hostile stamps: clocks that jump, captures from the far future or past,
// limits beyond the arms' history. Found by a hostile review; the oracle is
// the requirement: a capture is fused with the arms at its own capture time
// or refused with a reason, never fused early, never with a capture of
// another instant, and one bad stamp never holds back the good ones.
#include <chrono>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "perception/cloud_pipeline.hpp"

namespace {

namespace dp = duet::perception;
using clock = dp::SensorClock;
using namespace std::chrono_literals;

dp::CloudPipelineConfig rig() {
  dp::CloudPipelineConfig c;
  c.stereo_intrinsics = *dp::PinholeIntrinsics::create(100, 100, 2, 2, 4, 4);
  return c;
}

dp::LidarCapture scan_at(clock::time_point t) {
  dp::LidarCapture s{t, {}};
  s.lidar_cloud.push_back(Eigen::Vector3f(1.0f, 0.0f, 0.0f));
  return s;
}

dp::PanoramaCapture image_at(clock::time_point t) {
  return {t, dp::ImageRgb8{8, 4, std::vector<dp::Rgb8>(32, dp::Rgb8{10, 20, 30})}};
}

/// Arms recorded every ms over [from, to].
void record(dp::CloudPipeline& p, clock::time_point from, clock::time_point to) {
  for (auto t = from; t <= to; t += 1ms) p.record_arms(t, dp::Vec7::Constant(1.0), dp::Vec7::Constant(2.0));
}

}  // namespace

TEST_CASE("pipeline: fuse_after beyond the arms' history, or below max_skew, is refused", "[perception][pipeline]") {
  dp::CloudPipelineConfig c = rig();
  c.fuse_after = 501ms;
  CHECK_FALSE(dp::CloudPipeline::create(c));
  c.fuse_after = 500ms;
  CHECK(dp::CloudPipeline::create(c));
  c.fuse_after = 20ms;
  c.max_skew = 30ms;
  CHECK_FALSE(dp::CloudPipeline::create(c));
}

TEST_CASE("pipeline: a scan from the far future is refused and holds back no later scan", "[perception][pipeline]") {
  auto p = dp::CloudPipeline::create(rig());
  REQUIRE(p);
  const clock::time_point t0{};
  record(*p, t0, t0 + 1000ms);
  CHECK_FALSE(p->add(scan_at(t0 + 1h)));
  CHECK_FALSE(p->add(scan_at(clock::time_point::max())));
  for (int k = 0; k < 5; ++k) REQUIRE(p->add(scan_at(t0 + 100ms + k * 100ms)));
  std::vector<dp::FusedCloud> fused;
  std::vector<std::string> errors;
  p->poll(t0 + 1000ms, fused, errors);
  CHECK(errors.empty());
  REQUIRE(fused.size() == 5);
  for (const dp::FusedCloud& f : fused) CHECK(f.arms.found());
}

TEST_CASE("pipeline: a scan is fused no earlier than fuse_after after its capture, in capture order",
          "[perception][pipeline]") {
  auto p = dp::CloudPipeline::create(rig());
  REQUIRE(p);
  const clock::time_point t0 = clock::time_point{} + 10s;
  record(*p, t0, t0 + 300ms);
  REQUIRE(p->add(scan_at(t0 + 200ms)));
  REQUIRE(p->add(scan_at(t0 + 100ms)));  // late: queued before the other
  std::vector<dp::FusedCloud> fused;
  std::vector<std::string> errors;
  p->poll(t0 + 100ms + p->config().fuse_after - 1ns, fused, errors);
  CHECK(fused.empty());
  p->poll(t0 + 100ms + p->config().fuse_after, fused, errors);
  REQUIRE(fused.size() == 1);
  CHECK(fused[0].cloud.capture_time == t0 + 100ms);
  p->poll(t0 + 200ms + p->config().fuse_after, fused, errors);
  REQUIRE(fused.size() == 2);
  CHECK(fused[1].cloud.capture_time == t0 + 200ms);
}

TEST_CASE("pipeline: an image of another instant is never used, even with stamps at the clock's ends",
          "[perception][pipeline]") {
  auto p = dp::CloudPipeline::create(rig());
  REQUIRE(p);
  // No arm state yet: stamps are not judged against one, and nothing overflows.
  REQUIRE(p->add(image_at(clock::time_point::max())));
  REQUIRE(p->add(scan_at(clock::time_point::min())));
  std::vector<dp::FusedCloud> fused;
  std::vector<std::string> errors;
  p->poll(clock::time_point::max(), fused, errors);
  REQUIRE(fused.size() == 1);
  CHECK(std::isnan(fused[0].image_skew_ms));
  CHECK(fused[0].lidar_colours.painted == 0);
  CHECK_FALSE(fused[0].arms.found());
}

TEST_CASE("pipeline: images older than fuse_after + max_skew are dropped, the nearest within max_skew is used",
          "[perception][pipeline]") {
  auto p = dp::CloudPipeline::create(rig());
  REQUIRE(p);
  const clock::time_point t0{};
  record(*p, t0, t0 + 2000ms);
  for (int k = 0; k <= 20; ++k) REQUIRE(p->add(image_at(t0 + k * 100ms)));  // 0 … 2 s
  REQUIRE(p->add(scan_at(t0 + 1910ms)));
  REQUIRE(p->add(scan_at(t0 + 1950ms)));  // 50 ms from both images: beyond max_skew
  std::vector<dp::FusedCloud> fused;
  std::vector<std::string> errors;
  p->poll(t0 + 2000ms + p->config().fuse_after, fused, errors);
  REQUIRE(fused.size() == 2);
  CHECK(fused[0].image_skew_ms == Approx(10.0));
  CHECK(fused[0].lidar_colours.painted == 1);
  CHECK(std::isnan(fused[1].image_skew_ms));
  CHECK(fused[1].lidar_colours.painted == 0);
}

TEST_CASE("pipeline: a full queue refuses the next scan", "[perception][pipeline]") {
  auto p = dp::CloudPipeline::create(rig());
  REQUIRE(p);
  const clock::time_point t0{};
  record(*p, t0, t0 + 100ms);
  for (std::size_t k = 0; k < dp::CloudPipeline::max_queued_scans; ++k)
    REQUIRE(p->add(scan_at(t0 + std::chrono::milliseconds(k))));
  const auto refused = p->add(scan_at(t0 + 100ms));
  REQUIRE_FALSE(refused);
  CHECK(refused.error().find("full") != std::string::npos);
}
