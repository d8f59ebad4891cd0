#pragma once
/// @file
/// Images as the perception parts read them: row-major, row 0 at the top,
/// pixel (col, row) at `[row * width + col]`. A colour image and a depth
/// grid share the layout, so a registered pair indexes alike.

#include <cstddef>
#include <vector>

#include <duet/perception/point_cloud.hpp>

namespace duet::perception {

struct ImageRgb8 {
  int width = 0, height = 0;
  std::vector<Rgb8> pixels;  ///< width · height, row-major

  /// True when the size is positive and there is one pixel per cell.
  [[nodiscard]] bool consistent() const noexcept {
    return width > 0 && height > 0 &&
           pixels.size() == static_cast<std::size_t>(width) * static_cast<std::size_t>(height);
  }
  [[nodiscard]] const Rgb8& at(int col, int row) const noexcept { return pixels[index(col, row)]; }
  [[nodiscard]] Rgb8& at(int col, int row) noexcept { return pixels[index(col, row)]; }

 private:
  [[nodiscard]] std::size_t index(int col, int row) const noexcept {
    return static_cast<std::size_t>(row) * static_cast<std::size_t>(width) + static_cast<std::size_t>(col);
  }
};

/// A depth grid [m] (a stereo camera's, along its optical axis); NaN where
/// the camera has no depth.
struct DepthImage {
  int width = 0, height = 0;
  std::vector<float> depth_m;  ///< width · height, row-major

  [[nodiscard]] bool consistent() const noexcept {
    return width > 0 && height > 0 &&
           depth_m.size() == static_cast<std::size_t>(width) * static_cast<std::size_t>(height);
  }
};

}  // namespace duet::perception
