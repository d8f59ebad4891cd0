// libFuzzer target for the clouds' wire decoder
// (examples/perception/cloud_codec.hpp): any bytes either decode to a
// consistent cloud of the size the header declares, or give a typed error
// that leaves the output untouched — never a crash, a leak, undefined
// behaviour or a large allocation (libFuzzer's -rss_limit_mb catches those).

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <span>
#include <vector>

#include <perception/cloud_codec.hpp>

using namespace duet::perception;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  // Most mutations of the header would stop at its checksum (which the unit
  // test covers): set it right, so that the fields and the payload behind
  // them get fuzzed.
  std::vector<std::uint8_t> input(data, data + size);
  if (size >= cloud_codec_header_size)
    detail::cloud_codec::put_u32(input.data() + 80, detail::cloud_codec::fnv1a(std::span(input.data(), 80)));
  const std::uint8_t* bytes = input.data();
  PointCloud out;
  out.push_back(Eigen::Vector3f(1, 2, 3), Rgb8{4, 5, 6}, PointStatus::occluded);
  auto r = decode_cloud(std::span(bytes, size), out, std::size_t{1} << 20);
  if (!r) {
    if (r.error().what().empty() || r.error().offset > size) std::abort();
    if (out.size() != 1 || !out.consistent() || out.status[0] != PointStatus::occluded) std::abort();
    return 0;
  }
  std::uint64_t declared = 0;
  for (int i = 0; i < 8; ++i) declared |= std::uint64_t{bytes[20 + i]} << (8 * i);
  if (!out.consistent() || out.size() != declared) std::abort();
  for (PointStatus s : out.status)
    if (static_cast<int>(s) > static_cast<int>(PointStatus::uncoloured)) std::abort();
  return 0;
}
