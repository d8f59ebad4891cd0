// The clouds' wire codec (examples/perception/cloud_codec.hpp), from its
// requirement: every decoded point within max_error_m (Euclidean) of its
// original, in the same order; colours within half a quantisation step;
// status and stamp exact; anything malformed a typed error that leaves the
// output untouched. The oracles are the original clouds (the distance is
// computed here, in double) and the bytes the encoder produced.

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <cstdint>
#include <limits>
#include <numbers>
#include <random>
#include <span>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include <perception/cloud_codec.hpp>

#include "support/seed.hpp"

using duet::InputErrorCode;
using namespace duet::perception;

namespace {

constexpr PointStatus kStatuses[] = {PointStatus::painted, PointStatus::not_in_view, PointStatus::occluded,
                                     PointStatus::uncoloured};

/// A small rotating LiDAR in a box room, column by column (all beams of one
/// azimuth, then the next), with range noise and colours from a checker
/// texture; unpainted points are black.
PointCloud scan_of_room(std::mt19937_64& rng, int beams, int columns, double noise_m) {
  std::normal_distribution<double> noise(0.0, noise_m);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  const Eigen::Vector3d half(4.0, 3.0, 1.5);  // the room's half extents [m]
  const Eigen::Vector3d sensor(0.7, -0.4, 0.2);
  PointCloud cloud;
  cloud.reserve(static_cast<std::size_t>(beams * columns));
  for (int c = 0; c < columns; ++c) {
    const double az = 2.0 * std::numbers::pi * c / columns;
    for (int b = 0; b < beams; ++b) {
      const double el = (-15.0 + 30.0 * b / std::max(1, beams - 1)) * std::numbers::pi / 180.0;
      const Eigen::Vector3d d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
      double t = std::numeric_limits<double>::infinity();
      for (int k = 0; k < 3; ++k) {
        if (d[k] > 1e-12) t = std::min(t, (half[k] - sensor[k]) / d[k]);
        if (d[k] < -1e-12) t = std::min(t, (-half[k] - sensor[k]) / d[k]);
      }
      const Eigen::Vector3d p = sensor + (t + noise(rng)) * d;
      const bool painted = u01(rng) < 0.9;
      const int checker = (static_cast<int>(std::floor(p.x() * 2)) + static_cast<int>(std::floor(p.y() * 2)) +
                           static_cast<int>(std::floor(p.z() * 2))) & 1;
      const auto shade = static_cast<std::uint8_t>(checker ? 200 + c % 40 : 30 + b % 20);
      const Rgb8 colour = painted ? Rgb8{shade, static_cast<std::uint8_t>(shade / 2), static_cast<std::uint8_t>(255 - shade)}
                                  : Rgb8{};
      cloud.push_back(p.cast<float>(), colour, painted ? PointStatus::painted : kStatuses[1 + rng() % 3]);
    }
  }
  return cloud;
}

/// Uniform points in a cube of half extent `half_m` about `centre`, random
/// colours and statuses.
PointCloud random_cloud(std::mt19937_64& rng, std::size_t n, const Eigen::Vector3d& centre, double half_m) {
  std::uniform_real_distribution<double> u(-half_m, half_m);
  PointCloud cloud;
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d p = centre + Eigen::Vector3d(u(rng), u(rng), u(rng));
    cloud.push_back(p.cast<float>(),
                    Rgb8{static_cast<std::uint8_t>(rng()), static_cast<std::uint8_t>(rng()), static_cast<std::uint8_t>(rng())},
                    kStatuses[rng() % 4]);
  }
  return cloud;
}

void shuffle(PointCloud& cloud, std::mt19937_64& rng) {
  std::vector<std::size_t> order(cloud.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::shuffle(order.begin(), order.end(), rng);
  PointCloud out;
  for (std::size_t i : order) out.push_back(cloud.points[i], cloud.colours[i], cloud.status[i]);
  cloud = std::move(out);
}

int channel_error(std::uint8_t a, std::uint8_t b) { return std::abs(int{a} - int{b}); }

/// Half a colour step: 2^(8 - bits) levels share a code.
int colour_bound(int colour_bits) { return colour_bits >= 8 ? 0 : 1 << (8 - colour_bits - 1); }

/// Encodes, decodes and checks the requirement point by point.
void check_round_trip(const PointCloud& cloud, const CloudCodecConfig& config, std::int64_t stamp) {
  std::vector<std::uint8_t> bytes;
  auto encoded = encode_cloud(cloud, stamp, config, bytes);
  INFO((encoded ? std::string("encoded") : encoded.error().what()));
  REQUIRE(encoded);
  PointCloud decoded;
  decoded.push_back(Eigen::Vector3f(9, 9, 9));  // replaced, not appended to
  auto result = decode_cloud(bytes, decoded);
  INFO((result ? std::string("decoded") : result.error().what()));
  REQUIRE(result);
  CHECK(*result == stamp);
  REQUIRE(decoded.consistent());
  REQUIRE(decoded.size() == cloud.size());
  double worst_m = 0.0;
  int worst_colour = 0;
  std::size_t status_mismatches = 0;
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    worst_m = std::max(worst_m, (cloud.points[i].cast<double>() - decoded.points[i].cast<double>()).norm());
    worst_colour = std::max({worst_colour, channel_error(cloud.colours[i].r, decoded.colours[i].r),
                             channel_error(cloud.colours[i].g, decoded.colours[i].g),
                             channel_error(cloud.colours[i].b, decoded.colours[i].b)});
    if (cloud.status[i] != decoded.status[i]) ++status_mismatches;
  }
  INFO("worst position error " << worst_m << " m, bound " << config.max_error_m << " m; " << cloud.size() << " points, "
                               << bytes.size() << " bytes");
  CHECK(worst_m <= config.max_error_m);
  CHECK(worst_colour <= colour_bound(config.colour_bits));
  CHECK(status_mismatches == 0);
}

CloudCodecConfig make_config(double max_error_m, int colour_bits = 8) {
  CloudCodecConfig c;
  c.max_error_m = max_error_m;
  c.colour_bits = colour_bits;
  auto valid = CloudCodecConfig::create(c);
  REQUIRE(valid);
  return *valid;
}

}  // namespace

TEST_CASE("Cloud codec: the config refuses what it cannot honour", "[cloud_codec]") {
  CloudCodecConfig c;
  CHECK(CloudCodecConfig::create(c));
  for (double e : {0.0, -1e-3, std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity(), 10.0}) {
    c = {};
    c.max_error_m = e;
    auto r = CloudCodecConfig::create(c);
    REQUIRE_FALSE(r);
    CHECK(std::string(r.error().argument) == "max_error_m");
  }
  for (int bits : {0, 9, -1}) {
    c = {};
    c.colour_bits = bits;
    CHECK_FALSE(CloudCodecConfig::create(c));
  }
  for (int level : {-1000000, 1000}) {
    c = {};
    c.zstd_level = level;
    CHECK_FALSE(CloudCodecConfig::create(c));
  }
  c = {};
  c.max_points = 0;
  CHECK_FALSE(CloudCodecConfig::create(c));
}

TEST_CASE("Cloud codec: every point comes back within the error bound, in order", "[cloud_codec]") {
  std::mt19937_64 rng(duet::test::seed());
  SECTION("ordered scans and the same scans shuffled") {
    for (double e : {0.001, 0.004, 0.0002}) {
      for (int colour_bits : {8, 6, 4}) {
        PointCloud cloud = scan_of_room(rng, 16, 300, 0.005);
        check_round_trip(cloud, make_config(e, colour_bits), 1'700'000'000'123'456'789);
        shuffle(cloud, rng);
        check_round_trip(cloud, make_config(e, colour_bits), -5);
      }
    }
  }
  SECTION("tiny, room-sized and large extents") {
    for (int trial = 0; trial < 20; ++trial) {
      const Eigen::Vector3d centre(std::uniform_real_distribution<double>(-50, 50)(rng), 3.0, -2.0);
      for (double half : {1e-5, 0.01, 5.0, 400.0}) {
        check_round_trip(random_cloud(rng, 1 + rng() % 2000, centre, half), make_config(0.001), trial);
      }
    }
  }
  SECTION("single points, far from the origin, and duplicates") {
    for (int trial = 0; trial < 50; ++trial) {
      std::uniform_real_distribution<double> u(-2000, 2000);
      PointCloud one;
      one.push_back(Eigen::Vector3f(static_cast<float>(u(rng)), static_cast<float>(u(rng)), static_cast<float>(u(rng))),
                    Rgb8{255, 0, 128}, PointStatus::occluded);
      check_round_trip(one, make_config(0.001), trial);
      PointCloud same;
      for (int i = 0; i < 300; ++i) same.push_back(one.points[0], Rgb8{1, 2, 3}, PointStatus::painted);
      check_round_trip(same, make_config(0.001, 5), trial);
    }
  }
  SECTION("the empty cloud") {
    check_round_trip(PointCloud{}, make_config(0.001), 42);
  }
  SECTION("extreme colours under every quantisation") {
    PointCloud cloud;
    for (int v = 0; v < 256; ++v) {
      const auto c = static_cast<std::uint8_t>(v);
      cloud.push_back(Eigen::Vector3f(0.001f * static_cast<float>(v), 0, 0), Rgb8{c, static_cast<std::uint8_t>(255 - v), c},
                      PointStatus::painted);
    }
    for (int bits = 1; bits <= 8; ++bits) check_round_trip(cloud, make_config(0.001, bits), bits);
  }
  SECTION("a million points of a scan, once") {
    check_round_trip(scan_of_room(rng, 64, 16384, 0.005), make_config(0.001), 7);
  }
}

TEST_CASE("Cloud codec: encode refuses a cloud it cannot represent, output untouched", "[cloud_codec]") {
  std::mt19937_64 rng(duet::test::seed() + 1);
  const CloudCodecConfig config = make_config(0.001);
  const std::vector<std::uint8_t> sentinel{1, 2, 3};
  std::vector<std::uint8_t> out = sentinel;

  PointCloud cloud = random_cloud(rng, 100, Eigen::Vector3d::Zero(), 1.0);
  for (float bad : {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity(),
                    -std::numeric_limits<float>::infinity()}) {
    for (int axis = 0; axis < 3; ++axis) {
      PointCloud broken = cloud;
      const int index = static_cast<int>(rng() % 100);
      broken.points[static_cast<std::size_t>(index)][axis] = bad;
      auto r = encode_cloud(broken, 0, config, out);
      REQUIRE_FALSE(r);
      CHECK(r.error().code == InputErrorCode::not_finite);
      CHECK(r.error().index == index);
      CHECK(out == sentinel);
    }
  }
  {
    PointCloud broken = cloud;
    broken.status.pop_back();
    auto r = encode_cloud(broken, 0, config, out);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == InputErrorCode::wrong_size);
    CHECK(out == sentinel);
  }
  {
    // 2^31 grid steps of ~1 mm are ~2500 km: an extent of 4000 km cannot be held.
    PointCloud broken = cloud;
    broken.points[3] = Eigen::Vector3f(-2.0e6f, 0, 0);
    broken.points[7] = Eigen::Vector3f(2.0e6f, 0, 0);
    auto r = encode_cloud(broken, 0, config, out);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == InputErrorCode::out_of_range);
    CHECK(out == sentinel);
  }
  {
    // A float cannot carry 10 µm at 1000 m (its spacing there is 61 µm).
    PointCloud far = cloud;
    far.points[5] = Eigen::Vector3f(1000.0f, 0, 0);
    auto r = encode_cloud(far, 0, make_config(1e-5), out);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == InputErrorCode::out_of_range);
    CHECK(out == sentinel);
  }
  {
    CloudCodecConfig small = config;
    small.max_points = 50;
    auto r = encode_cloud(cloud, 0, *CloudCodecConfig::create(small), out);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == InputErrorCode::out_of_range);
    CHECK(out == sentinel);
  }
}

namespace {

/// A decode that fails must leave `out` as it was.
PointCloud sentinel_cloud() {
  PointCloud c;
  c.push_back(Eigen::Vector3f(1, 2, 3), Rgb8{4, 5, 6}, PointStatus::occluded);
  c.push_back(Eigen::Vector3f(7, 8, 9), Rgb8{}, PointStatus::not_in_view);
  return c;
}

bool same_cloud(const PointCloud& a, const PointCloud& b) {
  return a.points == b.points && a.colours == b.colours && a.status == b.status;
}

}  // namespace

TEST_CASE("Cloud codec: malformed bytes give a typed error, never a crash", "[cloud_codec]") {
  std::mt19937_64 rng(duet::test::seed() + 2);
  PointCloud cloud = scan_of_room(rng, 8, 40, 0.005);
  std::vector<std::uint8_t> bytes;
  REQUIRE(encode_cloud(cloud, 99, make_config(0.001), bytes));
  const PointCloud sentinel = sentinel_cloud();

  SECTION("every truncation") {
    for (std::size_t length = 0; length < bytes.size(); ++length) {
      PointCloud out = sentinel;
      auto r = decode_cloud(std::span(bytes.data(), length), out);
      INFO("length " << length << " of " << bytes.size());
      REQUIRE_FALSE(r);
      CHECK_FALSE(r.error().what().empty());
      CHECK(same_cloud(out, sentinel));
    }
    PointCloud out = sentinel;
    auto r = decode_cloud(std::span(bytes.data(), 0), out);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == CloudDecodeErrorCode::truncated);
  }
  SECTION("trailing bytes") {
    std::vector<std::uint8_t> longer = bytes;
    longer.push_back(0);
    PointCloud out = sentinel;
    auto r = decode_cloud(longer, out);
    REQUIRE_FALSE(r);
    CHECK(same_cloud(out, sentinel));
  }
  SECTION("random byte flips") {
    std::size_t errors = 0;
    for (int trial = 0; trial < 3000; ++trial) {
      std::vector<std::uint8_t> bad = bytes;
      const int flips = 1 + static_cast<int>(rng() % 4);
      for (int f = 0; f < flips; ++f) bad[rng() % bad.size()] ^= static_cast<std::uint8_t>(1 + rng() % 255);
      PointCloud out = sentinel;
      auto r = decode_cloud(bad, out);
      if (r) {
        // Only where the format cannot tell: a cloud of the declared size.
        CHECK(out.consistent());
        CHECK(out.size() == cloud.size());
      } else {
        ++errors;
        CHECK_FALSE(r.error().what().empty());
        CHECK(r.error().offset <= bad.size());
        CHECK(same_cloud(out, sentinel));
      }
    }
    // The header and the payload carry checksums: nearly every flip is caught.
    CHECK(errors >= 2990);
  }
  SECTION("a wrong magic, a version from the future") {
    std::vector<std::uint8_t> bad = bytes;
    bad[0] ^= 0xFF;
    PointCloud out = sentinel;
    auto r = decode_cloud(bad, out);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == CloudDecodeErrorCode::bad_magic);
    bad = bytes;
    bad[4] = 99;
    r = decode_cloud(bad, out);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == CloudDecodeErrorCode::unsupported_version);
    CHECK(same_cloud(out, sentinel));
  }
  SECTION("more points than the caller accepts") {
    PointCloud many;
    for (int i = 0; i < 200000; ++i) many.push_back(Eigen::Vector3f(1, 1, 1), Rgb8{}, PointStatus::uncoloured);
    std::vector<std::uint8_t> small;
    REQUIRE(encode_cloud(many, 0, make_config(0.001), small));
    CHECK(small.size() < 2000);  // the same point 200 000 times
    PointCloud out = sentinel;
    auto r = decode_cloud(small, out, 199999);
    REQUIRE_FALSE(r);
    CHECK(r.error().code == CloudDecodeErrorCode::too_many_points);
    CHECK(same_cloud(out, sentinel));
    REQUIRE(decode_cloud(small, out, 200000));
    CHECK(out.size() == 200000);
  }
}

TEST_CASE("Cloud codec: calls reuse their buffers without mixing clouds up", "[cloud_codec]") {
  std::mt19937_64 rng(duet::test::seed() + 3);
  const PointCloud big = scan_of_room(rng, 32, 2000, 0.005);  // two blocks and a part
  const PointCloud small = random_cloud(rng, 77, Eigen::Vector3d(1, 2, 3), 0.5);
  std::vector<std::uint8_t> bytes_big, bytes_small, bytes;
  REQUIRE(encode_cloud(big, 1, make_config(0.001), bytes_big));
  REQUIRE(encode_cloud(small, 2, make_config(0.004, 5), bytes_small));
  // The same `out` again and again, with other configs: the same bytes as into a fresh vector.
  for (int round = 0; round < 2; ++round) {
    REQUIRE(encode_cloud(big, 1, make_config(0.001), bytes));
    CHECK(bytes == bytes_big);
    REQUIRE(encode_cloud(small, 2, make_config(0.004, 5), bytes));
    CHECK(bytes == bytes_small);
  }
  PointCloud out;
  for (int round = 0; round < 2; ++round) {
    REQUIRE(decode_cloud(bytes_big, out) == 1);
    REQUIRE(out.size() == big.size());
    double worst = 0.0;
    for (std::size_t i = 0; i < big.size(); ++i)
      worst = std::max(worst, (big.points[i].cast<double>() - out.points[i].cast<double>()).norm());
    CHECK(worst <= 0.001);
    CHECK(out.colours == big.colours);
    CHECK(out.status == big.status);
    REQUIRE(decode_cloud(bytes_small, out) == 2);
    REQUIRE(out.size() == small.size());
    CHECK(out.status == small.status);
    // A failure after a success leaves the last good cloud alone.
    const PointCloud kept = out;
    std::vector<std::uint8_t> bad = bytes_big;
    bad[bad.size() / 2] ^= 0x5A;
    CHECK_FALSE(decode_cloud(bad, out));
    CHECK(same_cloud(out, kept));
  }
}

TEST_CASE("Cloud codec: every committed fuzzer seed decodes", "[cloud_codec]") {
  // The seeds (tests/fuzz/cloud_seeds) are valid clouds of the current format.
#ifdef DUET_CLOUD_SEEDS_DIR
  const std::filesystem::path dir = DUET_CLOUD_SEEDS_DIR;
#else
  const std::filesystem::path dir = std::filesystem::path(__FILE__).parent_path() / "fuzz" / "cloud_seeds";
#endif
  REQUIRE(std::filesystem::is_directory(dir));
  std::size_t seeds = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    if (entry.path().extension() != ".dpcc") continue;
    std::ifstream file(entry.path(), std::ios::binary);
    const std::vector<std::uint8_t> bytes((std::istreambuf_iterator<char>(file)), std::istreambuf_iterator<char>());
    PointCloud out = sentinel_cloud();
    auto r = decode_cloud(bytes, out);
    INFO(entry.path().filename().string() << ": " << (r ? std::string("decoded") : r.error().what()));
    CHECK(r);
    CHECK(out.consistent());
    ++seeds;
  }
  CHECK(seeds >= 6);
}

namespace {

/// `bytes` with its payload replaced by `raw` (the uncompressed blocks),
/// recompressed and the header's size and checksum set right: what a buggy
/// or hostile encoder could send past both checksums.
std::vector<std::uint8_t> with_raw_payload(const std::vector<std::uint8_t>& bytes, const std::vector<std::uint8_t>& raw) {
  std::vector<std::uint8_t> frame(ZSTD_compressBound(raw.size()));
  ZSTD_CCtx* cctx = ZSTD_createCCtx();
  ZSTD_CCtx_setParameter(cctx, ZSTD_c_checksumFlag, 1);
  const std::size_t size = ZSTD_compress2(cctx, frame.data(), frame.size(), raw.data(), raw.size());
  ZSTD_freeCCtx(cctx);
  REQUIRE_FALSE(ZSTD_isError(size));
  std::vector<std::uint8_t> out(cloud_codec_header_size + size);
  for (std::size_t i = 0; i < cloud_codec_header_size; ++i) out[i] = bytes[i];
  for (std::size_t i = 0; i < size; ++i) out[cloud_codec_header_size + i] = frame[i];
  for (int i = 0; i < 4; ++i) out[static_cast<std::size_t>(76 + i)] = static_cast<std::uint8_t>(size >> (8 * i));
  const std::uint32_t h = detail::cloud_codec::fnv1a(std::span(out.data(), 80));
  for (int i = 0; i < 4; ++i) out[static_cast<std::size_t>(80 + i)] = static_cast<std::uint8_t>(h >> (8 * i));
  return out;
}

}  // namespace

TEST_CASE("Cloud codec: a checksummed payload that breaks the block layout is corrupt", "[cloud_codec]") {
  // One block of 1000 points, one byte a code on every axis, some escapes.
  std::mt19937_64 rng(duet::test::seed() + 4);
  PointCloud cloud;
  std::uniform_real_distribution<double> u(-0.05, 0.05);
  for (int i = 0; i < 1000; ++i) {
    const double jump = i % 50 == 0 ? 3.0 : 0.0;  // an escape on every axis every 50 points
    cloud.push_back(Eigen::Vector3f(static_cast<float>(jump + u(rng)), static_cast<float>(jump + u(rng)), static_cast<float>(u(rng) - jump)),
                    Rgb8{static_cast<std::uint8_t>(i), 7, 200}, kStatuses[i % 4]);
  }
  std::vector<std::uint8_t> bytes;
  REQUIRE(encode_cloud(cloud, 5, make_config(0.001, 6), bytes));
  std::vector<std::uint8_t> raw(64 * 1024);
  const std::size_t raw_size = ZSTD_decompress(raw.data(), raw.size(), bytes.data() + cloud_codec_header_size,
                                               bytes.size() - cloud_codec_header_size);
  REQUIRE_FALSE(ZSTD_isError(raw_size));
  raw.resize(raw_size);
  REQUIRE(raw[0] == 1);
  REQUIRE(raw[1] == 1);
  REQUIRE(raw[2] == 1);
  const std::uint32_t escapes_x = detail::cloud_codec::get_u32(raw.data() + 4);
  REQUIRE(escapes_x >= 10);
  {
    PointCloud out;  // the unchanged payload, recompressed, decodes
    REQUIRE(decode_cloud(with_raw_payload(bytes, raw), out) == 5);
  }
  const std::size_t m = 1000;
  const std::size_t planes = 16 + 3 * m + 4 * (escapes_x + detail::cloud_codec::get_u32(raw.data() + 8) +
                                               detail::cloud_codec::get_u32(raw.data() + 12));
  struct Damage {
    const char* what;
    std::vector<std::uint8_t> raw;
  };
  std::vector<Damage> damages;
  const auto damaged = [&](const char* what, auto&& change) {
    std::vector<std::uint8_t> r = raw;
    change(r);
    damages.push_back({what, std::move(r)});
  };
  damaged("bytes per code 5", [](auto& r) { r[1] = 5; });
  damaged("bytes per code 0", [](auto& r) { r[2] = 0; });
  damaged("reserved byte", [](auto& r) { r[3] = 1; });
  damaged("one escape fewer", [&](auto& r) { detail::cloud_codec::put_u32(r.data() + 4, escapes_x - 1); });
  damaged("one escape more", [&](auto& r) { detail::cloud_codec::put_u32(r.data() + 4, escapes_x + 1); });
  damaged("escapes beyond the block", [](auto& r) { detail::cloud_codec::put_u32(r.data() + 8, 0xFFFFFFF0u); });
  damaged("an escaped code not escaped", [](auto& r) {
    for (std::size_t i = 16; i < 16 + 1000; ++i)
      if (r[i] == 0xFF) {
        r[i] = 0;
        break;
      }
  });
  damaged("a status 4", [&](auto& r) { r[planes + 3 * m + 17] = 4; });
  damaged("a colour code 2^6 + 1", [&](auto& r) { r[planes + 0] = static_cast<std::uint8_t>(r[planes + 0] + 65); });
  damaged("a byte too many", [](auto& r) { r.push_back(0); });
  damaged("a byte too few", [](auto& r) { r.pop_back(); });
  damaged("no blocks", [](auto& r) { r.clear(); });
  const PointCloud sentinel = sentinel_cloud();
  for (const Damage& d : damages) {
    PointCloud out = sentinel;
    auto r = decode_cloud(with_raw_payload(bytes, d.raw), out);
    INFO(d.what << ": " << (r ? std::string("decoded") : r.error().what()));
    REQUIRE_FALSE(r);
    CHECK(r.error().code == CloudDecodeErrorCode::corrupt);
    CHECK(same_cloud(out, sentinel));
  }
}
