#include "assys/occupancy.hpp"

#include <opencv2/imgproc.hpp>

#include <Eigen/Geometry>
#include <algorithm>
#include <chrono>
#include <climits>
#include <cmath>
#include <cstring>
#include <numeric>
#include <stdexcept>
#include <string>

namespace assys {

namespace {

constexpr uint32_t kNotInView = 0xFFFFFFFFu;
constexpr uint8_t kFree = static_cast<uint8_t>(VoxelState::kFree);
constexpr uint8_t kOccupied = static_cast<uint8_t>(VoxelState::kOccupied);
constexpr uint8_t kRobot = static_cast<uint8_t>(VoxelState::kRobot);
constexpr uint8_t kBlind = static_cast<uint8_t>(VoxelState::kBlind);
// PixelLabel codes (change_detection.hpp): bit 0 set = not free (FOREGROUND 1, UNKNOWN 3).
constexpr uint8_t kLabelForeground = 1;
constexpr int64_t kMaxVoxels = int64_t(1) << 28;

using Clock = std::chrono::steady_clock;
double msSince(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

std::string vecString(const Eigen::Vector3d& v) {
  return "(" + std::to_string(v.x()) + ", " + std::to_string(v.y()) + ", " + std::to_string(v.z()) + ")";
}

// Squared normalised radius up to which the radial distortion r -> r (1 + k1 r^2 + k2 r^4 + k3 r^6)
// is increasing (with a 10 % slope reserve). Beyond it the polynomial folds back and a point far
// outside the field of view could land inside the image: such points count as not in view.
double validRadiusSquared(const Distortion& d) {
  constexpr double kStep = 1e-3, kCap = 10.0;
  for (double r = kStep; r <= kCap; r += kStep) {
    const double r2 = r * r;
    const double slope = 1.0 + r2 * (3.0 * d.k1 + r2 * (5.0 * d.k2 + r2 * 7.0 * d.k3));
    if (slope < 0.1) return (r - kStep) * (r - kStep);
  }
  return kCap * kCap;
}

// Distorted pixel of a world point; false when behind the camera or outside the valid radius.
struct Projector {
  const CameraModel& cam;
  double r2_valid;
  bool operator()(const Eigen::Vector3d& X, Eigen::Vector2d* uv) const {
    const Eigen::Vector3d pc = cam.R * X + cam.t;
    if (!(pc.z() > 1e-6)) return false;
    const Eigen::Vector2d xn(pc.x() / pc.z(), pc.y() / pc.z());
    if (!(xn.squaredNorm() <= r2_valid)) return false;
    *uv = normalizedToPixel(cam.K, distortNormalized(xn, cam.dist));
    return uv->allFinite();
  }
};

int bitsFor(uint64_t max_value) {  // bits to hold 0..max_value
  int bits = 0;
  while ((max_value >> bits) != 0) ++bits;
  return bits;
}

// Row minimum of the separable Euclidean distance transform: out[x] = min over |dx| <= radius of
// h[x + dx] + dx^2, where h is padded by `radius` on both sides. Compiled for AVX2 and a plain
// baseline, chosen at load time; the loop over x vectorises (16-bit lanes).
__attribute__((target_clones("avx2", "default"))) void rowMinimum(const uint16_t* h, int lo, int hi,
                                                                  int radius, uint16_t* out) {
  for (int x = lo; x <= hi; ++x) out[x] = h[x];
  for (int dx = 1; dx <= radius; ++dx) {
    const uint16_t c = static_cast<uint16_t>(dx * dx);
    const uint16_t* left = h - dx;
    const uint16_t* right = h + dx;
    for (int x = lo; x <= hi; ++x) {
      const uint16_t m = std::min(left[x], right[x]) + c;
      out[x] = std::min(out[x], m);
    }
  }
}

// D^2: exact squared Euclidean distance from every pixel centre to the nearest not-free pixel
// centre, min(D^2, S^2). Separable (Rosenfeld & Pfaltz's two 1D passes, the scheme of Felzenszwalb
// & Huttenlocher, "Distance transforms of sampled functions", 2012, with a brute-force row step
// instead of the lower envelope because the radius is small): g = vertical distance to the nearest
// not-free pixel of the column, capped at S, then D^2(x) = min_dx dx^2 + g(x + dx)^2.
// Capping is exact below S: a term with |dx| >= S or with a capped g is >= S^2.
// Throws if a label is not one of the four codes.
// Returns bit 0 set if some pixel is free (BACKGROUND / SHADOW), bit 1 if some is FOREGROUND.
int squaredDistanceToNotFree(const cv::Mat& labels, int camera, int S, std::vector<uint8_t>* g_buf,
                             std::vector<uint16_t>* pad_buf, std::vector<uint16_t>* d2) {
  const int W = labels.cols, H = labels.rows;
  const uint8_t cap = static_cast<uint8_t>(S);
  g_buf->resize(size_t(W) * H);
  d2->resize(size_t(W) * H);
  uint8_t* g = g_buf->data();
  // Downward pass (with the label check), then upward.
  uint8_t any_free = 0, any_foreground = 0;
  for (int y = 0; y < H; ++y) {
    const uint8_t* l = labels.ptr<uint8_t>(y);
    uint8_t* gy = g + size_t(y) * W;
    const uint8_t* gprev = y > 0 ? gy - W : nullptr;
    uint8_t bad = 0, free_row = 0, fg_row = 0;
    for (int x = 0; x < W; ++x) {
      bad |= l[x];
      free_row |= static_cast<uint8_t>(~l[x] & 1);
      fg_row |= static_cast<uint8_t>(l[x] == kLabelForeground);
    }
    any_free |= free_row;
    any_foreground |= fg_row;
    if (bad & ~3u) {
      for (int x = 0; x < W; ++x)
        if (l[x] > 3)
          throw std::invalid_argument("labels[" + std::to_string(camera) + "] has value " +
                                      std::to_string(l[x]) + " at (x=" + std::to_string(x) +
                                      ", y=" + std::to_string(y) +
                                      "); expected 0 BACKGROUND, 1 FOREGROUND, 2 SHADOW or 3 UNKNOWN");
    }
    if (gprev) {
      for (int x = 0; x < W; ++x) {
        const uint8_t up = static_cast<uint8_t>(std::min<int>(gprev[x] + 1, cap));
        gy[x] = (l[x] & 1) ? uint8_t(0) : up;
      }
    } else {
      for (int x = 0; x < W; ++x) gy[x] = (l[x] & 1) ? uint8_t(0) : cap;
    }
  }
  for (int y = H - 2; y >= 0; --y) {
    uint8_t* gy = g + size_t(y) * W;
    const uint8_t* gnext = gy + W;
    for (int x = 0; x < W; ++x) gy[x] = static_cast<uint8_t>(std::min<int>(gy[x], gnext[x] + 1));
  }
  // Row step.
  const int R = S - 1;
  const uint16_t S2 = static_cast<uint16_t>(S * S);
  pad_buf->assign(size_t(W) + 2 * R, S2);
  uint16_t* h = pad_buf->data() + R;
  for (int y = 0; y < H; ++y) {
    const uint8_t* gy = g + size_t(y) * W;
    uint16_t* out = d2->data() + size_t(y) * W;
    uint8_t row_min = cap;
    for (int x = 0; x < W; ++x) row_min = std::min(row_min, gy[x]);  // vectorised
    if (row_min == cap) {  // no not-free pixel within S rows: everything saturates
      std::fill(out, out + W, S2);
      continue;
    }
    int first = 0, last = W - 1;
    while (gy[first] == cap) ++first;
    while (gy[last] == cap) --last;
    for (int x = 0; x < W; ++x) h[x] = static_cast<uint16_t>(gy[x] * gy[x]);
    const int lo = std::max(0, first - R), hi = std::min(W - 1, last + R);
    std::fill(out, out + lo, S2);
    std::fill(out + hi + 1, out + W, S2);
    rowMinimum(h, lo, hi, R, out);
  }
  return (any_free ? 1 : 0) | (any_foreground ? 2 : 0);
}

// dst[k] = src[k] for values known to fit (restrict: lets the loop vectorise).
void narrowCopy(const uint16_t* __restrict src, size_t n, uint8_t* __restrict dst) {
  for (size_t k = 0; k < n; ++k) dst[k] = static_cast<uint8_t>(src[k]);
}

struct UnionFind {
  std::vector<int32_t> parent;
  explicit UnionFind(size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0); }
  int32_t find(int32_t a) {
    while (parent[a] != a) {
      parent[a] = parent[parent[a]];
      a = parent[a];
    }
    return a;
  }
  void unite(int32_t a, int32_t b) {
    a = find(a);
    b = find(b);
    if (a == b) return;
    if (a < b) std::swap(a, b);
    parent[a] = b;
  }
};

struct Run {
  int32_t z0, z1;  // inclusive
  int32_t column;  // ix * ny + iy
  bool seen;
};

}  // namespace

void OccupancyConfig::validate() const {
  if (!min_mm.allFinite() || !max_mm.allFinite())
    throw std::invalid_argument("min_mm and max_mm must be finite, got " + vecString(min_mm) + " and " +
                                vecString(max_mm));
  for (int k = 0; k < 3; ++k)
    if (!(max_mm[k] > min_mm[k]))
      throw std::invalid_argument("max_mm must exceed min_mm on every axis, got min " + vecString(min_mm) +
                                  " max " + vecString(max_mm));
  if (!(std::isfinite(voxel_mm) && voxel_mm > 0))
    throw std::invalid_argument("voxel_mm must be a positive number, got " + std::to_string(voxel_mm));
  if (!(std::isfinite(margin_px) && margin_px >= 0))
    throw std::invalid_argument("margin_px must be >= 0, got " + std::to_string(margin_px));
  double n = 1;
  for (int k = 0; k < 3; ++k) n *= std::ceil((max_mm[k] - min_mm[k]) / voxel_mm);
  if (n > double(kMaxVoxels))
    throw std::invalid_argument("the grid would have " + std::to_string(n) + " voxels (limit " +
                                std::to_string(kMaxVoxels) + "): use larger voxels or a smaller volume");
}

Eigen::Vector3d OccupancyGrid::voxelCenter(int ix, int iy, int iz) const {
  return config_.min_mm + (Eigen::Vector3d(ix, iy, iz).array() + 0.5).matrix() * config_.voxel_mm;
}

int32_t OccupancyGrid::pixelIndex(int camera, int64_t voxel) const {
  const uint32_t e = table_.at(camera).at(voxel);
  return e == kNotInView ? -1 : static_cast<int32_t>(e >> pixel_shift_[camera]);
}

int32_t OccupancyGrid::squaredThreshold(int camera, int64_t voxel) const {
  const uint32_t e = table_.at(camera).at(voxel);
  if (e == kNotInView) return -1;
  return static_cast<int32_t>((e & ((1u << pixel_shift_[camera]) - 1u)) << threshold_shift_[camera]);
}

OccupancyGrid::OccupancyGrid(std::vector<CameraModel> cameras, const OccupancyConfig& config)
    : config_(config), cameras_(std::move(cameras)) {
  config_.validate();
  if (cameras_.empty()) throw std::invalid_argument("occupancy needs at least one camera");
  if (cameras_.size() > 255) throw std::invalid_argument("occupancy supports at most 255 cameras");
  const double s = config_.voxel_mm;
  for (int k = 0; k < 3; ++k)
    shape_[k] = static_cast<int>(std::ceil((config_.max_mm[k] - config_.min_mm[k]) / s - 1e-9));
  shape_ = shape_.cwiseMax(1);
  const int nx = shape_.x(), ny = shape_.y(), nz = shape_.z();
  n_voxels_ = int64_t(nx) * ny * nz;
  coverage_.assign(n_voxels_, 0);

  uint32_t max_threshold_all = 0;
  std::vector<std::vector<int32_t>> pixels(cameras_.size());
  std::vector<std::vector<uint32_t>> thresholds(cameras_.size());
  const size_t plane = size_t(ny + 1) * (nz + 1);
  std::vector<Eigen::Vector2d> lat_a(plane), lat_b(plane);
  std::vector<uint8_t> ok_a(plane), ok_b(plane);
  for (size_t c = 0; c < cameras_.size(); ++c) {
    const CameraModel& cam = cameras_[c];
    if (cam.width <= 0 || cam.height <= 0)
      throw std::invalid_argument("camera " + std::to_string(c) + " has no image size");
    const uint64_t n_pixels = uint64_t(cam.width) * cam.height;
    if (bitsFor(n_pixels) > 26)
      throw std::invalid_argument("camera " + std::to_string(c) + " image is too large for the voxel table");
    const Projector project{cam, validRadiusSquared(cam.dist)};
    auto fill_plane = [&](int ix, std::vector<Eigen::Vector2d>& lat, std::vector<uint8_t>& ok) {
      for (int iy = 0; iy <= ny; ++iy)
        for (int iz = 0; iz <= nz; ++iz) {
          const size_t k = size_t(iy) * (nz + 1) + iz;
          const Eigen::Vector3d X = config_.min_mm + Eigen::Vector3d(ix, iy, iz) * s;
          ok[k] = project(X, &lat[k]);
        }
    };
    auto& pix = pixels[c];
    auto& thr = thresholds[c];
    pix.assign(n_voxels_, -1);
    thr.assign(n_voxels_, 0);
    fill_plane(0, lat_a, ok_a);
    for (int ix = 0; ix < nx; ++ix) {
      fill_plane(ix + 1, lat_b, ok_b);
      for (int iy = 0; iy < ny; ++iy)
        for (int iz = 0; iz < nz; ++iz) {
          const int64_t v = flatIndex(ix, iy, iz);
          Eigen::Vector2d u;
          if (!project(voxelCenter(ix, iy, iz), &u)) continue;
          double r2 = 0;
          bool corners_ok = true;
          for (int dy = 0; dy < 2 && corners_ok; ++dy)
            for (int dz = 0; dz < 2; ++dz) {
              const size_t k = size_t(iy + dy) * (nz + 1) + iz + dz;
              if (!ok_a[k] || !ok_b[k]) {
                corners_ok = false;
                break;
              }
              r2 = std::max({r2, (lat_a[k] - u).squaredNorm(), (lat_b[k] - u).squaredNorm()});
            }
          if (!corners_ok) continue;
          const double px = std::floor(u.x() + 0.5), py = std::floor(u.y() + 0.5);
          const double T =
              std::sqrt(r2) + config_.margin_px + std::sqrt(0.5) + std::hypot(u.x() - px, u.y() - py) + 1e-9;
          if (!(T <= kMaxDiscPx)) continue;
          const double k = std::floor(T);
          if (px - k < 0 || py - k < 0 || px + k > cam.width - 1 || py + k > cam.height - 1) continue;
          pix[v] = static_cast<int32_t>(py) * cam.width + static_cast<int32_t>(px);
          thr[v] = static_cast<uint32_t>(std::floor(T * T));
        }
      std::swap(lat_a, lat_b);
      std::swap(ok_a, ok_b);
    }
  }
  // Pack (pixel, threshold code) into one word per voxel and camera.
  table_.resize(cameras_.size());
  pixel_shift_.resize(cameras_.size());
  threshold_shift_.resize(cameras_.size());
  for (size_t c = 0; c < cameras_.size(); ++c) {
    const int pix_bits = bitsFor(uint64_t(cameras_[c].width) * cameras_[c].height);
    const int code_bits = 32 - pix_bits;
    const uint32_t code_max = (1u << code_bits) - 1u;
    uint32_t max_thr = 0;
    for (int64_t v = 0; v < n_voxels_; ++v)
      if (pixels[c][v] >= 0) max_thr = std::max(max_thr, thresholds[c][v]);
    int shift = 0;
    while (((uint64_t(max_thr) + (1u << shift) - 1) >> shift) > code_max) ++shift;
    pixel_shift_[c] = code_bits;
    threshold_shift_[c] = shift;
    auto& tab = table_[c];
    tab.assign(n_voxels_, kNotInView);
    for (int64_t v = 0; v < n_voxels_; ++v) {
      if (pixels[c][v] < 0) continue;
      const uint32_t code = static_cast<uint32_t>((uint64_t(thresholds[c][v]) + (1u << shift) - 1) >> shift);
      tab[v] = (uint32_t(pixels[c][v]) << code_bits) | code;
      max_threshold_all = std::max(max_threshold_all, code << shift);
      ++coverage_[v];
    }
    pixels[c] = {};
    thresholds[c] = {};
  }
  // Blocks of kBlock^3 voxels (clipped at the grid's end): per camera the pixel p_b of the block
  // (rounded mean of its voxels' pixels) and a threshold whose disc holds every voxel's disc,
  // thr_b >= (|p_v - p_b| + sqrt(thr_v))^2. A block found free therefore proves each of its voxels
  // free by the voxel rule itself: the result is identical, only faster in empty space.
  blocks_ = ((shape_.array() + kBlock - 1) / kBlock).matrix();
  const int64_t n_blocks = int64_t(blocks_.x()) * blocks_.y() * blocks_.z();
  block_pixel_.assign(cameras_.size(), std::vector<int32_t>(n_blocks, -1));
  block_threshold_.assign(cameras_.size(), std::vector<uint32_t>(n_blocks, 0));
  block_reject_.assign(cameras_.size(), std::vector<uint32_t>(n_blocks, 0));
  uint32_t max_reject_threshold = 0;
  const double max_block_thr = kMaxDiscPx * kMaxDiscPx;
  uint32_t max_block_threshold = 0;
  for (size_t c = 0; c < cameras_.size(); ++c) {
    const int W = cameras_[c].width;
    for (int bx = 0; bx < blocks_.x(); ++bx)
      for (int by = 0; by < blocks_.y(); ++by)
        for (int bz = 0; bz < blocks_.z(); ++bz) {
          const int64_t b = (int64_t(bx) * blocks_.y() + by) * blocks_.z() + bz;
          const int x1 = std::min(nx, (bx + 1) * kBlock), y1 = std::min(ny, (by + 1) * kBlock),
                    z1 = std::min(nz, (bz + 1) * kBlock);
          double sx = 0, sy = 0;
          int n = 0;
          bool all_in_view = true;
          for (int ix = bx * kBlock; ix < x1 && all_in_view; ++ix)
            for (int iy = by * kBlock; iy < y1 && all_in_view; ++iy)
              for (int iz = bz * kBlock; iz < z1; ++iz) {
                const int32_t p = pixelIndex(static_cast<int>(c), flatIndex(ix, iy, iz));
                if (p < 0) {
                  all_in_view = false;
                  break;
                }
                sx += p % W;
                sy += p / W;
                ++n;
              }
          if (!all_in_view) continue;
          const double pbx = std::floor(sx / n + 0.5), pby = std::floor(sy / n + 0.5);
          double need = 0, spread = 0;
          for (int ix = bx * kBlock; ix < x1; ++ix)
            for (int iy = by * kBlock; iy < y1; ++iy)
              for (int iz = bz * kBlock; iz < z1; ++iz) {
                const int64_t v = flatIndex(ix, iy, iz);
                const int32_t p = pixelIndex(static_cast<int>(c), v);
                const double offset = std::hypot(p % W - pbx, p / W - pby);
                const double reach = offset + std::sqrt(double(squaredThreshold(static_cast<int>(c), v)));
                need = std::max(need, reach * reach);
                spread = std::max(spread, offset);
              }
          need = std::ceil(need + 1e-6);
          if (need > max_block_thr) continue;
          // Tested on the 4x4-pooled not-free image: a pixel lies within 1.5 sqrt(2) of its cell's
          // centre, so |p - q| >= 4 |P - Q| - 3 sqrt(2) for p in cell P and q in cell Q; the block is
          // free if every not-free cell Q has 4 |P - Q| - 3 sqrt(2) > sqrt(need).
          const double x_cells = (std::sqrt(need) + 3.0 * std::sqrt(2.0)) / kPool;
          const int wc = (W + kPool - 1) / kPool;
          block_pixel_[c][b] = (static_cast<int32_t>(pby) / kPool) * wc + static_cast<int32_t>(pbx) / kPool;
          block_threshold_[c][b] = static_cast<uint32_t>(std::floor(x_cells * x_cells + 1e-6));
          max_block_threshold = std::max(max_block_threshold, block_threshold_[c][b]);
          // The converse, for skipping: every voxel pixel p_v lies within `spread` of p_b, so its
          // cell is within (spread + 3 sqrt(2)) / 4 cells of P; if no cell that close holds a free
          // pixel, every voxel of the block fails in this camera (D^2(p_v) = 0).
          const double r_cells = (spread + 3.0 * std::sqrt(2.0)) / kPool;
          block_reject_[c][b] = static_cast<uint32_t>(std::floor(r_cells * r_cells + 1e-6));
          max_reject_threshold = std::max(max_reject_threshold, block_reject_[c][b]);
        }
  }
  block_saturation_ = static_cast<int>(std::floor(std::sqrt(double(max_block_threshold)))) + 1;
  while (int64_t(block_saturation_) * block_saturation_ <= max_block_threshold) ++block_saturation_;
  reject_saturation_ = static_cast<int>(std::floor(std::sqrt(double(max_reject_threshold)))) + 1;
  while (int64_t(reject_saturation_) * reject_saturation_ <= max_reject_threshold) ++reject_saturation_;
  saturation_px_ = static_cast<int>(std::floor(std::sqrt(double(max_threshold_all)))) + 1;
  while (int64_t(saturation_px_) * saturation_px_ <= max_threshold_all) ++saturation_px_;
  // Sub-blocks of 2x2x2 voxels, tested on the exact D^2 inside blocks that were not free. Same
  // covering threshold as the blocks; a sub-block whose threshold reaches the saturation S^2 is
  // left to its voxels (S stays that of the voxels: no extra distance-transform work).
  sub_blocks_ = ((shape_.array() + 1) / 2).matrix();
  const int64_t n_sub = int64_t(sub_blocks_.x()) * sub_blocks_.y() * sub_blocks_.z();
  sub_block_table_.assign(cameras_.size(), std::vector<uint32_t>(n_sub, kNotInView));
  for (size_t c = 0; c < cameras_.size(); ++c) {
    const int W = cameras_[c].width;
    const int code_bits = pixel_shift_[c], shift = threshold_shift_[c];
    const uint32_t code_max = (1u << code_bits) - 1u;
    for (int sx = 0; sx < sub_blocks_.x(); ++sx)
      for (int sy = 0; sy < sub_blocks_.y(); ++sy)
        for (int sz = 0; sz < sub_blocks_.z(); ++sz) {
          const int x1 = std::min(nx, 2 * sx + 2), y1 = std::min(ny, 2 * sy + 2),
                    z1 = std::min(nz, 2 * sz + 2);
          double sum_x = 0, sum_y = 0;
          int n = 0;
          bool all_in_view = true;
          for (int ix = 2 * sx; ix < x1; ++ix)
            for (int iy = 2 * sy; iy < y1; ++iy)
              for (int iz = 2 * sz; iz < z1; ++iz) {
                const int32_t p = pixelIndex(static_cast<int>(c), flatIndex(ix, iy, iz));
                all_in_view &= p >= 0;
                sum_x += p % W;
                sum_y += p / W;
                ++n;
              }
          if (!all_in_view) continue;
          const double pbx = std::floor(sum_x / n + 0.5), pby = std::floor(sum_y / n + 0.5);
          double need = 0;
          for (int ix = 2 * sx; ix < x1; ++ix)
            for (int iy = 2 * sy; iy < y1; ++iy)
              for (int iz = 2 * sz; iz < z1; ++iz) {
                const int64_t v = flatIndex(ix, iy, iz);
                const int32_t p = pixelIndex(static_cast<int>(c), v);
                const double reach = std::hypot(p % W - pbx, p / W - pby) +
                                     std::sqrt(double(squaredThreshold(static_cast<int>(c), v)));
                need = std::max(need, reach * reach);
              }
          const uint64_t thr = static_cast<uint64_t>(std::ceil(need + 1e-6));
          const uint64_t code = (thr + (uint64_t(1) << shift) - 1) >> shift;
          if (code > code_max || (code << shift) >= uint64_t(saturation_px_) * saturation_px_) continue;
          const int64_t sb = (int64_t(sx) * sub_blocks_.y() + sy) * sub_blocks_.z() + sz;
          const uint32_t pix = static_cast<uint32_t>(pby) * W + static_cast<uint32_t>(pbx);
          sub_block_table_[c][sb] = (pix << code_bits) | static_cast<uint32_t>(code);
        }
  }
  initial_state_.resize(n_voxels_);
  blind_columns_.assign(size_t(nx) * ny, 0);
  for (int64_t v = 0; v < n_voxels_; ++v) {
    initial_state_[v] = coverage_[v] ? kOccupied : kBlind;
    if (!coverage_[v]) blind_columns_[v / nz] = 1;
  }
}

void OccupancyGrid::update(const std::vector<cv::Mat>& labels, const std::vector<RobotCapsule>& capsules,
                           OccupancyResult* result) const {
  const auto t_start = Clock::now();
  if (labels.size() != cameras_.size())
    throw std::invalid_argument("expected " + std::to_string(cameras_.size()) +
                                " label images (one per camera), got " + std::to_string(labels.size()));
  for (size_t c = 0; c < labels.size(); ++c) {
    const cv::Mat& l = labels[c];
    if (l.type() != CV_8UC1 || l.rows != cameras_[c].height || l.cols != cameras_[c].width)
      throw std::invalid_argument(
          "labels[" + std::to_string(c) + "] must be uint8 " + std::to_string(cameras_[c].height) + "x" +
          std::to_string(cameras_[c].width) + " (the camera's size), got type " + std::to_string(l.type()) +
          " " + std::to_string(l.rows) + "x" + std::to_string(l.cols));
  }
  for (size_t i = 0; i < capsules.size(); ++i) {
    const RobotCapsule& k = capsules[i];
    if (!k.p0_mm.allFinite() || !k.p1_mm.allFinite() || !(std::isfinite(k.radius_mm) && k.radius_mm >= 0))
      throw std::invalid_argument("robot capsule " + std::to_string(i) +
                                  " must have finite ends and a radius >= 0");
  }
  const int nx = shape_.x(), ny = shape_.y(), nz = shape_.z();
  OccupancyTimings& tm = result->timings;

  // 1. Distance transforms.
  auto t0 = Clock::now();
  // Scratch images live per thread and are reused: fresh multi-megabyte buffers would cost page
  // faults on every set.
  thread_local std::vector<std::vector<uint16_t>> d2, d2_pooled;
  d2.resize(cameras_.size());
  d2_pooled.resize(cameras_.size());
  thread_local std::vector<std::vector<uint16_t>> d2_pooled_free;  // cells to the nearest free pixel's cell
  d2_pooled_free.resize(cameras_.size());
  std::vector<int> label_flags(cameras_.size(), 0);  // bit 0: some pixel free, bit 1: some FOREGROUND
  {
    thread_local std::vector<uint8_t> g;
    thread_local std::vector<uint16_t> pad;
    for (size_t c = 0; c < cameras_.size(); ++c) {
      const cv::Mat& l = labels[c];
      label_flags[c] = squaredDistanceToNotFree(l, static_cast<int>(c), saturation_px_, &g, &pad, &d2[c]);
      // Not-free cells of the 4x4-pooled image, for the block test.
      const int W = l.cols, H = l.rows, wc = (W + kPool - 1) / kPool, hc = (H + kPool - 1) / kPool;
      cv::Mat pooled(hc, wc, CV_8UC1, cv::Scalar(0));
      cv::Mat pooled_free(hc, wc, CV_8UC1, cv::Scalar(0));  // 1: the cell holds a free pixel
      for (int y = 0; y < H; ++y) {
        const uint8_t* row = l.ptr<uint8_t>(y);
        uint8_t* out = pooled.ptr<uint8_t>(y / kPool);
        uint8_t* out_free = pooled_free.ptr<uint8_t>(y / kPool);
        int x = 0;
        for (int cx = 0; cx < W / kPool; ++cx, x += kPool) {
          uint32_t w;
          std::memcpy(&w, row + x, 4);
          out[cx] |= (w & 0x01010101u) != 0;
          out_free[cx] |= (~w & 0x01010101u) != 0;
        }
        for (; x < W; ++x) {
          out[x / kPool] |= row[x] & 1;
          out_free[x / kPool] |= ~row[x] & 1;
        }
      }
      squaredDistanceToNotFree(pooled, static_cast<int>(c), block_saturation_, &g, &pad, &d2_pooled[c]);
      squaredDistanceToNotFree(pooled_free, static_cast<int>(c), reject_saturation_, &g, &pad,
                               &d2_pooled_free[c]);
    }
  }
  tm.distance_ms = msSince(t0);

  // 2. Robot.
  t0 = Clock::now();
  std::vector<uint8_t>& state = result->grid;
  state = initial_state_;
  std::vector<uint8_t> robot_columns(size_t(nx) * ny, 0);
  const double s = config_.voxel_mm;
  for (const RobotCapsule& cap : capsules) {
    const Eigen::Vector3d lo = cap.p0_mm.cwiseMin(cap.p1_mm).array() - cap.radius_mm;
    const Eigen::Vector3d hi = cap.p0_mm.cwiseMax(cap.p1_mm).array() + cap.radius_mm;
    Eigen::Vector3i i0, i1;
    for (int k = 0; k < 3; ++k) {
      i0[k] = static_cast<int>(std::max(0.0, std::ceil((lo[k] - config_.min_mm[k]) / s - 0.5)));
      i1[k] = static_cast<int>(
          std::min(double(shape_[k] - 1), std::floor((hi[k] - config_.min_mm[k]) / s - 0.5)));
    }
    const Eigen::Vector3d d = cap.p1_mm - cap.p0_mm;
    const double dd = d.squaredNorm();
    const double r2 = cap.radius_mm * cap.radius_mm;
    for (int ix = i0.x(); ix <= i1.x(); ++ix)
      for (int iy = i0.y(); iy <= i1.y(); ++iy)
        for (int iz = i0.z(); iz <= i1.z(); ++iz) {
          const Eigen::Vector3d w = voxelCenter(ix, iy, iz) - cap.p0_mm;
          const double t = dd > 0 ? std::clamp(w.dot(d) / dd, 0.0, 1.0) : 0.0;
          if ((w - t * d).squaredNorm() <= r2) {
            uint8_t& st = state[flatIndex(ix, iy, iz)];
            if (st != kBlind) {
              st = kRobot;
              robot_columns[int64_t(ix) * ny + iy] = 1;
            }
          }
        }
  }
  tm.robot_ms = msSince(t0);

  // 3. Free space, block by block: a block proven free by some camera frees all its OCCUPIED
  // voxels; in the other blocks each undecided voxel tries the cameras in turn and stops at the
  // first one that proves it free.
  t0 = Clock::now();
  {
    // Only cameras with some free pixel can prove anything free.
    std::vector<size_t> witnesses;
    for (size_t c = 0; c < cameras_.size(); ++c)
      if (label_flags[c] & 1) witnesses.push_back(c);
    const size_t n_cams = witnesses.size();
    std::vector<const uint32_t*> tabs(n_cams);
    std::vector<const uint16_t*> dists(n_cams), pooled(n_cams);
    std::vector<const int32_t*> bpix(n_cams);
    std::vector<const uint32_t*> bthr(n_cams), brej(n_cams);
    std::vector<const uint16_t*> pooled_free(n_cams);
    std::vector<int> pshift(n_cams), tshift(n_cams);
    std::vector<uint32_t> mask(n_cams);
    for (size_t i = 0; i < n_cams; ++i) {
      const size_t c = witnesses[i];
      tabs[i] = table_[c].data();
      dists[i] = d2[c].data();
      pooled[i] = d2_pooled[c].data();
      bpix[i] = block_pixel_[c].data();
      bthr[i] = block_threshold_[c].data();
      brej[i] = block_reject_[c].data();
      pooled_free[i] = d2_pooled_free[c].data();
      pshift[i] = pixel_shift_[c];
      tshift[i] = threshold_shift_[c];
      mask[i] = (1u << pixel_shift_[c]) - 1u;
    }
    // Block tests first, then one pass over the grid in memory order: spans of free blocks along
    // z are converted in one (vectorised) loop, the other voxels are tested one by one.
    const int64_t n_blocks = int64_t(blocks_.x()) * blocks_.y() * blocks_.z();
    // block_free: 1 = proven free by some camera, 2 = every camera fails at every voxel (they all
    // stay OCCUPIED without a test), 0 = test sub-blocks and voxels.
    std::vector<uint8_t> block_free(n_blocks, 0);
    for (int64_t bk = 0; bk < n_blocks; ++bk) {
      bool all_fail = true;
      for (size_t c = 0; c < n_cams; ++c) {
        const int32_t p = bpix[c][bk];
        if (p >= 0 && pooled[c][p] > bthr[c][bk]) {
          block_free[bk] = 1;
          break;
        }
        all_fail &= p >= 0 && pooled_free[c][p] > brej[c][bk];
      }
      if (!block_free[bk] && all_fail) block_free[bk] = 2;
    }
    uint8_t* st = state.data();
    // Voxel by voxel, cameras in turn, first proof wins. D^2 is read as uint8 when every value
    // fits (S^2 <= 255): a third of the cache footprint of the random reads.
    const bool narrow = saturation_px_ * saturation_px_ <= 255;
    thread_local std::vector<std::vector<uint8_t>> d2_8;
    d2_8.resize(narrow ? n_cams : 0);
    std::vector<const uint8_t*> dists8(n_cams);
    for (size_t i = 0; i < d2_8.size(); ++i) {
      const std::vector<uint16_t>& wide = d2[witnesses[i]];
      d2_8[i].resize(wide.size());
      narrowCopy(wide.data(), wide.size(), d2_8[i].data());
      dists8[i] = d2_8[i].data();
    }
    // The camera that proved the previous voxel free is tried first: neighbours are usually
    // proven by the same view (halves the tests inside another view's silhouette cone).
    size_t lead = 0;
    auto testVoxels = [&](const auto& dist_of, int64_t base, int iz0, int iz1) {
      for (int iz = iz0; iz < iz1; ++iz) {
        const int64_t v = base + iz;
        if (st[v] != kOccupied) continue;
        for (size_t k = 0; k < n_cams; ++k) {
          const size_t c = lead + k < n_cams ? lead + k : lead + k - n_cams;
          const uint32_t e = tabs[c][v];
          if (e != kNotInView && uint32_t(dist_of[c][e >> pshift[c]]) > ((e & mask[c]) << tshift[c])) {
            st[v] = kFree;
            lead = c;
            break;
          }
        }
      }
    };
    std::vector<const uint32_t*> sub_tabs(n_cams);
    for (size_t i = 0; i < n_cams; ++i) sub_tabs[i] = sub_block_table_[witnesses[i]].data();
    thread_local std::vector<uint8_t> sub_state;  // per sub-block: 0 not tested, 1 free, 2 not free
    sub_state.assign(size_t(sub_blocks_.x()) * sub_blocks_.y() * sub_blocks_.z(), 0);
    auto testSubBlock = [&](const auto& dist_of, int64_t sb) {
      for (size_t k = 0; k < n_cams; ++k) {
        const size_t c = lead + k < n_cams ? lead + k : lead + k - n_cams;
        const uint32_t e = sub_tabs[c][sb];
        if (e != kNotInView && uint32_t(dist_of[c][e >> pshift[c]]) > ((e & mask[c]) << tshift[c])) {
          lead = c;
          return true;
        }
      }
      return false;
    };
    for (int ix = 0; ix < nx; ++ix)
      for (int iy = 0; iy < ny; ++iy) {
        const int64_t base = flatIndex(ix, iy, 0);
        const uint8_t* bf =
            block_free.data() + (int64_t(ix / kBlock) * blocks_.y() + iy / kBlock) * blocks_.z();
        for (int bz = 0; bz < blocks_.z();) {
          if (bf[bz] == 2) {
            ++bz;
            continue;
          }
          if (bf[bz]) {
            int bz_end = bz + 1;
            while (bz_end < blocks_.z() && bf[bz_end] == 1) ++bz_end;
            uint8_t* span = st + base + bz * kBlock;
            const int len = std::min(nz, bz_end * kBlock) - bz * kBlock;
            for (int k = 0; k < len; ++k) span[k] = span[k] == kOccupied ? kFree : span[k];
            bz = bz_end;
            continue;
          }
          const int z1 = std::min(nz, (bz + 1) * kBlock);
          if (n_cams == 0) {
            ++bz;
            continue;
          }
          // Sub-blocks of this column inside the block, then the voxels of those not proven free.
          const int64_t sb_col = (int64_t(ix / 2) * sub_blocks_.y() + iy / 2) * sub_blocks_.z();
          for (int sz = bz * kBlock / 2; sz < (z1 + 1) / 2; ++sz) {
            uint8_t& known = sub_state[sb_col + sz];
            if (known == 0)
              known = (narrow ? testSubBlock(dists8, sb_col + sz) : testSubBlock(dists, sb_col + sz)) ? 1 : 2;
            const int za = 2 * sz, zb = std::min(z1, 2 * sz + 2);
            if (known == 1) {
              for (int iz = za; iz < zb; ++iz)
                st[base + iz] = st[base + iz] == kOccupied ? kFree : st[base + iz];
            } else if (narrow) {
              testVoxels(dists8, base, za, zb);
            } else {
              testVoxels(dists, base, za, zb);
            }
          }
          ++bz;
        }
      }
  }
  tm.free_ms = msSince(t0);

  // 4. Runs of OCCUPIED voxels along z, with their evidence.
  t0 = Clock::now();
  result->evidence.assign(n_voxels_, 0);
  uint8_t* ev = result->evidence.data();
  const int64_t n_columns = int64_t(nx) * ny;
  std::vector<int32_t> col_begin(n_columns + 1, 0);
  std::vector<Run> runs;
  for (int64_t col = 0; col < n_columns; ++col) {
    col_begin[col] = static_cast<int32_t>(runs.size());
    const uint8_t* st = state.data() + col * nz;
    const uint8_t* end = st + nz;
    const uint8_t* p = st;
    while (p < end) {
      p = static_cast<const uint8_t*>(std::memchr(p, kOccupied, size_t(end - p)));
      if (!p) break;
      const uint8_t* q = p;
      while (q < end && *q == kOccupied) ++q;
      runs.push_back(
          {static_cast<int32_t>(p - st), static_cast<int32_t>(q - st - 1), static_cast<int32_t>(col), false});
      p = q;
    }
  }
  col_begin[n_columns] = static_cast<int32_t>(runs.size());
  {
    std::vector<const uint32_t*> tabs;
    std::vector<const uint8_t*> pixels;
    std::vector<int> pshift;
    for (size_t c = 0; c < cameras_.size(); ++c) {
      if (!(label_flags[c] & 2)) continue;  // no FOREGROUND pixel in this view
      tabs.push_back(table_[c].data());
      pixels.push_back(labels[c].data);
      pshift.push_back(pixel_shift_[c]);
    }
    const size_t n_cams = tabs.size();
    for (Run& run : runs) {
      const int64_t base = int64_t(run.column) * nz;
      uint8_t any = 0;
      for (int iz = run.z0; iz <= run.z1; ++iz) {
        const int64_t v = base + iz;
        uint8_t count = 0;
        for (size_t c = 0; c < n_cams; ++c) {
          const uint32_t e = tabs[c][v];
          count += e != kNotInView && pixels[c][e >> pshift[c]] == kLabelForeground;
        }
        ev[v] = count;
        any |= count;
      }
      run.seen = any != 0;
    }
  }
  tm.evidence_ms = msSince(t0);

  // 5. Clusters: union of 26-adjacent runs (neighbour columns already visited: 4 of 8).
  t0 = Clock::now();
  UnionFind uf(runs.size());
  for (int ix = 0; ix < nx; ++ix)
    for (int iy = 0; iy < ny; ++iy) {
      const int64_t col = int64_t(ix) * ny + iy;
      const int a0 = col_begin[col], a1 = col_begin[col + 1];
      if (a0 == a1) continue;
      const int nbr[4][2] = {{ix - 1, iy - 1}, {ix - 1, iy}, {ix - 1, iy + 1}, {ix, iy - 1}};
      for (const auto& nb : nbr) {
        if (nb[0] < 0 || nb[1] < 0 || nb[1] >= ny) continue;
        const int64_t ncol = int64_t(nb[0]) * ny + nb[1];
        int i = a0, j = col_begin[ncol];
        const int j1 = col_begin[ncol + 1];
        // Maximal runs of one column are >= 2 apart, so advancing the one that ends first never
        // skips an adjacent pair (|z gap| <= 1 counts as adjacent: 26-connectivity).
        while (i < a1 && j < j1) {
          if (runs[i].z0 <= runs[j].z1 + 1 && runs[j].z0 <= runs[i].z1 + 1) uf.unite(i, j);
          if (runs[i].z1 < runs[j].z1)
            ++i;
          else
            ++j;
        }
      }
    }
  std::vector<int32_t> cluster_of(runs.size(), -1);
  std::vector<VoxelCluster>& clusters = result->clusters;
  clusters.clear();
  for (size_t r = 0; r < runs.size(); ++r) {
    const int32_t root = uf.find(static_cast<int32_t>(r));
    if (cluster_of[root] < 0) {
      cluster_of[root] = static_cast<int32_t>(clusters.size());
      VoxelCluster cl;
      cl.index_min = Eigen::Vector3i::Constant(INT_MAX);
      cl.index_max = Eigen::Vector3i::Constant(INT_MIN);
      clusters.push_back(cl);
    }
    cluster_of[r] = cluster_of[root];
    VoxelCluster& cl = clusters[cluster_of[r]];
    const Run& run = runs[r];
    const int ix = run.column / ny, iy = run.column % ny;
    cl.voxel_count += run.z1 - run.z0 + 1;
    cl.index_min = cl.index_min.cwiseMin(Eigen::Vector3i(ix, iy, run.z0));
    cl.index_max = cl.index_max.cwiseMax(Eigen::Vector3i(ix, iy, run.z1));
    cl.seen |= run.seen;
    // Adjacent ROBOT / BLIND voxels: scan only columns that hold any, and only for a flag the
    // cluster does not have yet.
    for (int jx = std::max(0, ix - 1); jx <= std::min(nx - 1, ix + 1); ++jx)
      for (int jy = std::max(0, iy - 1); jy <= std::min(ny - 1, iy + 1); ++jy) {
        const int64_t ncol = int64_t(jx) * ny + jy;
        const bool want_robot = !cl.touches_robot && robot_columns[ncol];
        const bool want_blind = !cl.touches_blind && blind_columns_[ncol];
        if (!want_robot && !want_blind) continue;
        const uint8_t* st = state.data() + ncol * nz;
        for (int iz = std::max(0, run.z0 - 1); iz <= std::min(nz - 1, run.z1 + 1); ++iz) {
          cl.touches_robot |= st[iz] == kRobot;
          cl.touches_blind |= st[iz] == kBlind;
        }
      }
  }
  // Footprint rows: per cluster and ix, the lowest and highest iy.
  std::vector<std::vector<std::pair<int, int>>> rows(clusters.size());
  for (size_t k = 0; k < clusters.size(); ++k)
    rows[k].assign(clusters[k].index_max.x() - clusters[k].index_min.x() + 1, {INT_MAX, INT_MIN});
  for (size_t r = 0; r < runs.size(); ++r) {
    const int k = cluster_of[r];
    const int ix = runs[r].column / ny, iy = runs[r].column % ny;
    auto& row = rows[k][ix - clusters[k].index_min.x()];
    row.first = std::min(row.first, iy);
    row.second = std::max(row.second, iy);
  }
  const double deg = 180.0 / M_PI;
  for (size_t k = 0; k < clusters.size(); ++k) {
    VoxelCluster& cl = clusters[k];
    cl.volume_mm3 = cl.voxel_count * s * s * s;
    // Corners of each footprint row's extreme cells, in mm relative to the cluster's lattice
    // corner: their convex hull contains every cell of the footprint.
    std::vector<cv::Point2f> pts;
    std::vector<Eigen::Vector2d> exact;
    for (size_t i = 0; i < rows[k].size(); ++i) {
      if (rows[k][i].first == INT_MAX) continue;
      const double x0 = double(i) * s, x1 = double(i + 1) * s;
      const double y0 = double(rows[k][i].first - cl.index_min.y()) * s;
      const double y1 = double(rows[k][i].second + 1 - cl.index_min.y()) * s;
      for (const Eigen::Vector2d& q : {Eigen::Vector2d(x0, y0), Eigen::Vector2d(x1, y0),
                                       Eigen::Vector2d(x0, y1), Eigen::Vector2d(x1, y1)}) {
        exact.push_back(q);
        pts.emplace_back(static_cast<float>(q.x()), static_cast<float>(q.y()));
      }
    }
    const cv::RotatedRect rect = cv::minAreaRect(pts);
    cv::Point2f corner[4];
    rect.points(corner);
    double theta = std::atan2(double(corner[1].y - corner[0].y), double(corner[1].x - corner[0].x));
    if (!std::isfinite(theta)) theta = 0;
    theta -= (M_PI / 2) * std::round(theta / (M_PI / 2));  // [-45, 45] deg: a box is symmetric under 90 deg
    if (theta >= M_PI / 4) theta -= M_PI / 2;
    // Extents recomputed in double along the chosen axes: containment does not depend on the
    // float precision of minAreaRect.
    const double ct = std::cos(theta), st = std::sin(theta);
    double amin = INFINITY, amax = -INFINITY, bmin = INFINITY, bmax = -INFINITY;
    for (const Eigen::Vector2d& q : exact) {
      const double a = q.x() * ct + q.y() * st, b = -q.x() * st + q.y() * ct;
      amin = std::min(amin, a);
      amax = std::max(amax, a);
      bmin = std::min(bmin, b);
      bmax = std::max(bmax, b);
    }
    constexpr double kPad = 1e-6;  // mm: corners exactly on the faces stay inside after rounding
    amin -= kPad, bmin -= kPad, amax += kPad, bmax += kPad;
    const double am = 0.5 * (amin + amax), bm = 0.5 * (bmin + bmax);
    const double ox = config_.min_mm.x() + cl.index_min.x() * s,
                 oy = config_.min_mm.y() + cl.index_min.y() * s;
    const double z0 = config_.min_mm.z() + cl.index_min.z() * s,
                 z1 = config_.min_mm.z() + (cl.index_max.z() + 1) * s;
    cl.box_center_mm = Eigen::Vector3d(ox + am * ct - bm * st, oy + am * st + bm * ct, 0.5 * (z0 + z1));
    cl.box_size_mm = Eigen::Vector3d(amax - amin, bmax - bmin, z1 - z0 + 2 * kPad);
    cl.box_yaw_deg = theta * deg;
  }
  // Largest first; rank[k] is the sorted position of unsorted cluster k, for the per-voxel ids.
  std::vector<int32_t> order(clusters.size());
  for (size_t k = 0; k < order.size(); ++k) order[k] = static_cast<int32_t>(k);
  std::sort(order.begin(), order.end(), [&clusters](int32_t i, int32_t j) {
    const VoxelCluster &a = clusters[i], &b = clusters[j];
    if (a.voxel_count != b.voxel_count) return a.voxel_count > b.voxel_count;
    return std::lexicographical_compare(a.index_min.data(), a.index_min.data() + 3, b.index_min.data(),
                                        b.index_min.data() + 3);
  });
  std::vector<VoxelCluster> sorted;
  sorted.reserve(clusters.size());
  std::vector<int32_t> rank(clusters.size());
  for (size_t k = 0; k < order.size(); ++k) {
    rank[order[k]] = static_cast<int32_t>(k);
    sorted.push_back(clusters[order[k]]);
  }
  clusters.swap(sorted);
  result->cluster_id.assign(n_voxels_, 0);
  for (size_t r = 0; r < runs.size(); ++r) {
    const Run& run = runs[r];
    const int32_t id = rank[cluster_of[r]] + 1;
    const int ix = run.column / ny, iy = run.column % ny;
    int32_t* col = result->cluster_id.data() + flatIndex(ix, iy, 0);
    for (int z = run.z0; z <= run.z1; ++z) col[z] = id;
  }
  tm.cluster_ms = msSince(t0);
  tm.total_ms = msSince(t_start);
}

}  // namespace assys
