// Occupancy on exact synthetic data: label images ray-cast from known boxes through the
// distortion model, the cell's camera triangle, independent checks (brute-force disc rule,
// box / voxel overlap, a plain BFS for the clusters).
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <queue>
#include <stdexcept>

#include "assys/occupancy.hpp"
#include "testing/synthetic_rig.hpp"

namespace {

using assys::OccupancyConfig;
using assys::OccupancyGrid;
using assys::OccupancyResult;
using assys::VoxelState;

constexpr uint8_t kBg = 0, kFg = 1, kUnknown = 3;

struct Aabb {
  Eigen::Vector3d lo, hi;
};

// Label image of a camera seeing axis-aligned boxes: a pixel is FOREGROUND when the ray through
// its centre meets a box, then the silhouette is grown by one pixel so that every pixel whose
// square meets the image of a box is FOREGROUND (the labels the safety argument assumes).
cv::Mat renderLabels(const assys::CameraModel& cam, const std::vector<Aabb>& boxes) {
  cv::Mat labels(cam.height, cam.width, CV_8UC1, cv::Scalar(kBg));
  const Eigen::Vector3d origin = cam.centerInWorld();
  for (int y = 0; y < cam.height; ++y)
    for (int x = 0; x < cam.width; ++x) {
      Eigen::Vector2d xn;
      if (!assys::undistortNormalized(assys::pixelToNormalized(cam.K, Eigen::Vector2d(x, y)), cam.dist, &xn))
        continue;
      const Eigen::Vector3d dir = cam.R.transpose() * Eigen::Vector3d(xn.x(), xn.y(), 1.0);
      for (const Aabb& b : boxes) {
        double t0 = 0, t1 = 1e9;
        for (int k = 0; k < 3 && t0 <= t1; ++k) {
          if (std::abs(dir[k]) < 1e-12) {
            if (origin[k] < b.lo[k] || origin[k] > b.hi[k]) t0 = 2e9;
            continue;
          }
          double ta = (b.lo[k] - origin[k]) / dir[k], tb = (b.hi[k] - origin[k]) / dir[k];
          if (ta > tb) std::swap(ta, tb);
          t0 = std::max(t0, ta);
          t1 = std::min(t1, tb);
        }
        if (t0 <= t1) labels.at<uint8_t>(y, x) = kFg;
      }
    }
  cv::Mat grown;
  cv::dilate(labels, grown, cv::Mat::ones(3, 3, CV_8UC1));
  return grown;
}

OccupancyConfig cellConfig(double voxel = 20.0) {
  OccupancyConfig c;
  c.min_mm = {400, -500, 0};
  c.max_mm = {1400, 500, 800};
  c.voxel_mm = voxel;
  return c;
}

bool overlaps(const Aabb& b, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
  for (int k = 0; k < 3; ++k)
    if (hi[k] < b.lo[k] || lo[k] > b.hi[k]) return false;
  return true;
}

struct Fixture {
  std::vector<assys::CameraModel> cams = assys::testing::cameraTriangle(true);
  Aabb cube{{800, -100, 0}, {1000, 100, 300}};
  OccupancyGrid grid{cams, cellConfig()};
  std::vector<cv::Mat> labels;
  Fixture() {
    for (const auto& cam : cams) labels.push_back(renderLabels(cam, {cube}));
  }
};

const Fixture& fixture() {
  static const Fixture f;
  return f;
}

int count(const std::vector<uint8_t>& grid, VoxelState s) {
  return static_cast<int>(std::count(grid.begin(), grid.end(), static_cast<uint8_t>(s)));
}

TEST(Occupancy, EmptyCellIsFreeWhereSeenBlindElsewhere) {
  const Fixture& f = fixture();
  std::vector<cv::Mat> empty;
  for (const auto& cam : f.cams) empty.emplace_back(cam.height, cam.width, CV_8UC1, cv::Scalar(kBg));
  OccupancyResult r;
  f.grid.update(empty, {}, &r);
  int blind = 0;
  for (int64_t v = 0; v < f.grid.voxelCount(); ++v) {
    const bool seen = f.grid.coverage()[v] > 0;
    EXPECT_EQ(r.grid[v], static_cast<uint8_t>(seen ? VoxelState::kFree : VoxelState::kBlind)) << v;
    blind += !seen;
  }
  EXPECT_TRUE(r.clusters.empty());
  EXPECT_EQ(count(r.grid, VoxelState::kOccupied), 0);
  // The centre of the cell is seen by all three cameras.
  const Eigen::Vector3i s = f.grid.shape();
  EXPECT_EQ(f.grid.coverage()[f.grid.flatIndex(s.x() / 2, s.y() / 2, 2)], 3);
}

TEST(Occupancy, EveryVoxelMeetingTheCubeIsOccupied) {
  const Fixture& f = fixture();
  OccupancyResult r;
  f.grid.update(f.labels, {}, &r);
  const Eigen::Vector3i s = f.grid.shape();
  const double h = f.grid.config().voxel_mm / 2;
  int meeting = 0, centre_inside = 0;
  for (int ix = 0; ix < s.x(); ++ix)
    for (int iy = 0; iy < s.y(); ++iy)
      for (int iz = 0; iz < s.z(); ++iz) {
        const Eigen::Vector3d c = f.grid.voxelCenter(ix, iy, iz);
        if (!overlaps(f.cube, c.array() - h, c.array() + h)) continue;
        ++meeting;
        const int64_t v = f.grid.flatIndex(ix, iy, iz);
        ASSERT_NE(r.grid[v], static_cast<uint8_t>(VoxelState::kFree)) << ix << " " << iy << " " << iz;
        const bool inside = (c.array() > f.cube.lo.array()).all() && (c.array() < f.cube.hi.array()).all();
        if (inside) {
          ++centre_inside;
          EXPECT_EQ(r.grid[v], static_cast<uint8_t>(VoxelState::kOccupied));
          // Seen from every camera that has it in view: its centre projects onto the silhouette.
          int in_view = 0;
          for (int c2 = 0; c2 < f.grid.cameraCount(); ++c2) in_view += f.grid.pixelIndex(c2, v) >= 0;
          EXPECT_EQ(r.evidence[v], in_view);
        }
      }
  EXPECT_GT(meeting, 1000);
  EXPECT_GT(centre_inside, 500);
}

TEST(Occupancy, FreeSpaceAwayFromTheCubeIsFree) {
  const Fixture& f = fixture();
  OccupancyResult r;
  f.grid.update(f.labels, {}, &r);
  const Eigen::Vector3i s = f.grid.shape();
  int checked = 0;
  for (int ix = 0; ix < s.x(); ++ix)
    for (int iy = 0; iy < s.y(); ++iy)
      for (int iz = 0; iz < s.z(); ++iz) {
        const int64_t v = f.grid.flatIndex(ix, iy, iz);
        const Eigen::Vector3d c = f.grid.voxelCenter(ix, iy, iz);
        // 400 mm beside the cube (its occlusion shadows reach about 150 mm past it): some camera
        // sees the floor through the voxel there.
        const double dx = std::max({f.cube.lo.x() - c.x(), c.x() - f.cube.hi.x(), 0.0});
        const double dy = std::max({f.cube.lo.y() - c.y(), c.y() - f.cube.hi.y(), 0.0});
        if (std::hypot(dx, dy) < 400 || f.grid.coverage()[v] == 0) continue;
        ++checked;
        EXPECT_EQ(r.grid[v], static_cast<uint8_t>(VoxelState::kFree)) << ix << " " << iy << " " << iz;
      }
  EXPECT_GT(checked, 10000);
}

// The grid's answer equals the rule evaluated by brute force over every pixel of every disc.
TEST(Occupancy, MatchesBruteForceDiscRule) {
  const Fixture& f = fixture();
  std::vector<cv::Mat> labels = f.labels;
  // Extra UNKNOWN and FOREGROUND speckle so the discs meet not-free pixels in many ways.
  cv::RNG rng(7);
  for (auto& l : labels) {
    l = l.clone();
    cv::rectangle(l, cv::Rect(40, 300, 120, 90), cv::Scalar(kUnknown), -1);
    for (int i = 0; i < 3000; ++i) l.at<uint8_t>(rng.uniform(0, l.rows), rng.uniform(0, l.cols)) = kFg;
  }
  OccupancyResult r;
  f.grid.update(labels, {}, &r);
  int tested = 0, free_count = 0;
  for (int64_t v = 0; v < f.grid.voxelCount(); v += 7) {
    bool expect_free = false;
    for (int c = 0; c < f.grid.cameraCount() && !expect_free; ++c) {
      const int32_t p = f.grid.pixelIndex(c, v);
      if (p < 0) continue;
      const int W = f.cams[c].width, px = p % W, py = p / W;
      const int thr = f.grid.squaredThreshold(c, v);
      const int k = static_cast<int>(std::sqrt(double(thr))) + 1;
      bool all_free = true;
      for (int dy = -k; dy <= k && all_free; ++dy)
        for (int dx = -k; dx <= k; ++dx) {
          if (dx * dx + dy * dy > thr) continue;
          ASSERT_TRUE(px + dx >= 0 && px + dx < W && py + dy >= 0 && py + dy < f.cams[c].height)
              << "disc leaves the image";
          if (labels[c].at<uint8_t>(py + dy, px + dx) & 1) {
            all_free = false;
            break;
          }
        }
      expect_free = all_free;
    }
    const uint8_t expected = f.grid.coverage()[v] == 0 ? 3 : (expect_free ? 0 : 1);
    ASSERT_EQ(r.grid[v], expected) << "voxel " << v;
    ++tested;
    free_count += expect_free;
  }
  EXPECT_GT(tested, 10000);
  EXPECT_GT(free_count, 1000);
  EXPECT_LT(free_count, tested - 1000);
}

TEST(Occupancy, UnseenIsOccupied) {
  const auto cams = assys::testing::cameraTriangle(true);
  OccupancyConfig config;  // wider than camera 0's view
  config.min_mm = {-300, -1800, 0};
  config.max_mm = {2100, 1800, 600};
  config.voxel_mm = 60;
  const OccupancyGrid grid(cams, config);
  // Camera 0 sees background, the others see nothing (UNKNOWN): what camera 0 cannot see stays
  // occupied even though nothing is there.
  std::vector<cv::Mat> labels;
  for (size_t c = 0; c < cams.size(); ++c)
    labels.emplace_back(cams[c].height, cams[c].width, CV_8UC1, cv::Scalar(c == 0 ? kBg : kUnknown));
  OccupancyResult r;
  grid.update(labels, {}, &r);
  int occupied = 0, free_count = 0;
  for (int64_t v = 0; v < grid.voxelCount(); ++v) {
    if (grid.coverage()[v] == 0) continue;
    const bool cam0 = grid.pixelIndex(0, v) >= 0;
    EXPECT_EQ(r.grid[v], static_cast<uint8_t>(cam0 ? VoxelState::kFree : VoxelState::kOccupied));
    EXPECT_EQ(r.evidence[v], 0);
    occupied += !cam0;
    free_count += cam0;
  }
  EXPECT_GT(occupied, 100);
  EXPECT_GT(free_count, 100);
  ASSERT_FALSE(r.clusters.empty());
  for (const auto& cl : r.clusters) EXPECT_FALSE(cl.seen);
}

TEST(Occupancy, BlindVoxelsLieOutsideEveryView) {
  const auto cams = assys::testing::cameraTriangle(true);
  OccupancyConfig config;
  config.min_mm = {-1500, -2500, 0};  // far wider than the cameras' fields of view
  config.max_mm = {3300, 2500, 400};
  config.voxel_mm = 100;
  const OccupancyGrid grid(cams, config);
  const Eigen::Vector3i s = grid.shape();
  int blind = 0;
  for (int ix = 0; ix < s.x(); ++ix)
    for (int iy = 0; iy < s.y(); ++iy)
      for (int iz = 0; iz < s.z(); ++iz) {
        const int64_t v = grid.flatIndex(ix, iy, iz);
        if (grid.coverage()[v] != 0) continue;
        ++blind;
        // Blind: the centre projects outside every image (or the disc leaves it).
        for (const auto& cam : cams) {
          Eigen::Matrix<double, 1, 3, Eigen::RowMajor> X = grid.voxelCenter(ix, iy, iz).transpose();
          Eigen::Matrix<double, 1, 2, Eigen::RowMajor> uv;
          assys::projectPoints(cam, X, uv);
          const bool centre_deep_inside =
              uv(0) > 60 && uv(0) < cam.width - 60 && uv(1) > 60 && uv(1) < cam.height - 60;
          EXPECT_FALSE(centre_deep_inside) << ix << " " << iy << " " << iz;
        }
      }
  EXPECT_GT(blind, s.prod() / 4);
  std::vector<cv::Mat> labels;
  for (const auto& cam : cams) labels.emplace_back(cam.height, cam.width, CV_8UC1, cv::Scalar(kBg));
  OccupancyResult r;
  grid.update(labels, {}, &r);
  EXPECT_EQ(count(r.grid, VoxelState::kBlind), blind);
  EXPECT_TRUE(r.clusters.empty());  // blind voxels are reported, never clustered
}

TEST(Occupancy, RobotCapsuleVoxels) {
  const Fixture& f = fixture();
  assys::RobotCapsule arm;
  arm.p0_mm = {600, -300, 500};
  arm.p1_mm = {1200, 300, 700};
  arm.radius_mm = 60;
  // The arm is masked UNKNOWN in every view, as change detection does.
  std::vector<cv::Mat> labels;
  for (const auto& cam : f.cams) {
    cv::Mat l(cam.height, cam.width, CV_8UC1, cv::Scalar(kBg));
    Eigen::Matrix<double, 2, 3, Eigen::RowMajor> ends;
    ends << arm.p0_mm.transpose(), arm.p1_mm.transpose();
    Eigen::Matrix<double, 2, 2, Eigen::RowMajor> uv;
    assys::projectPoints(cam, ends, uv);
    cv::line(l, cv::Point(int(uv(0, 0)), int(uv(0, 1))), cv::Point(int(uv(1, 0)), int(uv(1, 1))),
             cv::Scalar(kUnknown), 50);
    labels.push_back(l);
  }
  OccupancyResult r;
  f.grid.update(labels, {arm}, &r);
  const Eigen::Vector3i s = f.grid.shape();
  int robot = 0;
  for (int ix = 0; ix < s.x(); ++ix)
    for (int iy = 0; iy < s.y(); ++iy)
      for (int iz = 0; iz < s.z(); ++iz) {
        const int64_t v = f.grid.flatIndex(ix, iy, iz);
        const Eigen::Vector3d c = f.grid.voxelCenter(ix, iy, iz);
        const Eigen::Vector3d d = arm.p1_mm - arm.p0_mm;
        const double t = std::clamp((c - arm.p0_mm).dot(d) / d.squaredNorm(), 0.0, 1.0);
        const bool inside = (c - arm.p0_mm - t * d).norm() <= arm.radius_mm;
        if (f.grid.coverage()[v] == 0) continue;
        EXPECT_EQ(r.grid[v] == static_cast<uint8_t>(VoxelState::kRobot), inside)
            << ix << " " << iy << " " << iz;
        robot += inside;
      }
  EXPECT_GT(robot, 200);
  // What the arm hides around itself is occupied and flagged as touching the robot.
  ASSERT_FALSE(r.clusters.empty());
  bool any_touching = false;
  for (const auto& cl : r.clusters) any_touching |= cl.touches_robot;
  EXPECT_TRUE(any_touching);
}

// Plain BFS over the grid: 26-connected components of OCCUPIED voxels, sizes sorted.
std::vector<int> bfsComponentSizes(const OccupancyGrid& g, const std::vector<uint8_t>& grid) {
  const Eigen::Vector3i s = g.shape();
  std::vector<uint8_t> seen(grid.size(), 0);
  std::vector<int> sizes;
  for (int64_t v0 = 0; v0 < g.voxelCount(); ++v0) {
    if (grid[v0] != 1 || seen[v0]) continue;
    std::queue<int64_t> q;
    q.push(v0);
    seen[v0] = 1;
    int n = 0;
    while (!q.empty()) {
      const int64_t v = q.front();
      q.pop();
      ++n;
      const int ix = static_cast<int>(v / (int64_t(s.y()) * s.z())), iy = static_cast<int>(v / s.z() % s.y()),
                iz = static_cast<int>(v % s.z());
      for (int a = -1; a <= 1; ++a)
        for (int b = -1; b <= 1; ++b)
          for (int c = -1; c <= 1; ++c) {
            const int jx = ix + a, jy = iy + b, jz = iz + c;
            if (jx < 0 || jy < 0 || jz < 0 || jx >= s.x() || jy >= s.y() || jz >= s.z()) continue;
            const int64_t w = g.flatIndex(jx, jy, jz);
            if (grid[w] == 1 && !seen[w]) {
              seen[w] = 1;
              q.push(w);
            }
          }
    }
    sizes.push_back(n);
  }
  std::sort(sizes.rbegin(), sizes.rend());
  return sizes;
}

TEST(Occupancy, ClustersAreComponentsAndBoxesContainEveryVoxelCube) {
  const Fixture& f = fixture();
  // Two boxes, one of them rotated by 30 degrees (approximated by its corners' AABBs is not
  // enough: render the rotated one as a union of thin axis-aligned slabs).
  std::vector<Aabb> boxes = {f.cube};
  const double yaw = 30.0 * M_PI / 180.0;
  const Eigen::Vector2d centre(650, 300);
  for (int i = -20; i < 20; ++i) {  // 400 x 120 mm footprint, 250 mm high, rotated
    const Eigen::Vector2d axis(std::cos(yaw), std::sin(yaw));
    const Eigen::Vector2d p = centre + axis * (i * 10.0 + 5.0);
    boxes.push_back({{p.x() - 60, p.y() - 60, 0}, {p.x() + 60, p.y() + 60, 250}});
  }
  std::vector<cv::Mat> labels;
  for (const auto& cam : f.cams) labels.push_back(renderLabels(cam, boxes));
  OccupancyResult r;
  f.grid.update(labels, {}, &r);
  // Components equal a plain BFS.
  std::vector<int> sizes;
  for (const auto& cl : r.clusters) sizes.push_back(cl.voxel_count);
  EXPECT_EQ(sizes, bfsComponentSizes(f.grid, r.grid));
  ASSERT_GE(r.clusters.size(), 2u);
  // Every occupied voxel cube lies inside the box of the cluster holding it.
  const Eigen::Vector3i s = f.grid.shape();
  const double h = f.grid.config().voxel_mm / 2;
  int total = 0;
  for (const auto& cl : r.clusters) total += cl.voxel_count;
  EXPECT_EQ(total, count(r.grid, VoxelState::kOccupied));
  for (int ix = 0; ix < s.x(); ++ix)
    for (int iy = 0; iy < s.y(); ++iy)
      for (int iz = 0; iz < s.z(); ++iz) {
        if (r.grid[f.grid.flatIndex(ix, iy, iz)] != 1) continue;
        const Eigen::Vector3d c = f.grid.voxelCenter(ix, iy, iz);
        bool contained = false;
        for (const auto& cl : r.clusters) {
          const Eigen::Vector3i i(ix, iy, iz);
          if ((i.array() < cl.index_min.array()).any() || (i.array() > cl.index_max.array()).any()) continue;
          const double a = cl.box_yaw_deg * M_PI / 180.0;
          const Eigen::Matrix3d Rz = Eigen::AngleAxisd(a, Eigen::Vector3d::UnitZ()).toRotationMatrix();
          bool all = true;
          for (int k = 0; k < 8; ++k) {
            const Eigen::Vector3d corner =
                c + Eigen::Vector3d(k & 1 ? h : -h, k & 2 ? h : -h, k & 4 ? h : -h);
            const Eigen::Vector3d local = Rz.transpose() * (corner - cl.box_center_mm);
            all &= (local.cwiseAbs().array() <= cl.box_size_mm.array() / 2).all();
          }
          contained |= all;
        }
        ASSERT_TRUE(contained) << ix << " " << iy << " " << iz;
      }
  // The rotated box's cluster is not axis-aligned; its box is near its footprint's size.
  bool rotated = false;
  for (const auto& cl : r.clusters)
    if (cl.seen && std::abs(std::abs(cl.box_yaw_deg) - 30.0) < 8.0) rotated = true;
  EXPECT_TRUE(rotated);
}

TEST(Occupancy, RejectsBadInput) {
  const Fixture& f = fixture();
  OccupancyResult r;
  std::vector<cv::Mat> two(f.labels.begin(), f.labels.begin() + 2);
  EXPECT_THROW(f.grid.update(two, {}, &r), std::invalid_argument);
  std::vector<cv::Mat> small = f.labels;
  small[1] = cv::Mat(240, 320, CV_8UC1, cv::Scalar(0));
  EXPECT_THROW(f.grid.update(small, {}, &r), std::invalid_argument);
  std::vector<cv::Mat> wide = f.labels;
  wide[2] = cv::Mat(480, 640, CV_16UC1, cv::Scalar(0));
  EXPECT_THROW(f.grid.update(wide, {}, &r), std::invalid_argument);
  std::vector<cv::Mat> bad = f.labels;
  bad[0] = bad[0].clone();
  bad[0].at<uint8_t>(10, 10) = 7;
  EXPECT_THROW(f.grid.update(bad, {}, &r), std::invalid_argument);
  assys::RobotCapsule nan_capsule;
  nan_capsule.radius_mm = NAN;
  EXPECT_THROW(f.grid.update(f.labels, {nan_capsule}, &r), std::invalid_argument);
  OccupancyConfig flat = cellConfig();
  flat.max_mm.z() = flat.min_mm.z();
  EXPECT_THROW(OccupancyGrid(f.cams, flat), std::invalid_argument);
  OccupancyConfig no_voxel = cellConfig(0.0);
  EXPECT_THROW(OccupancyGrid(f.cams, no_voxel), std::invalid_argument);
  EXPECT_THROW(OccupancyGrid({}, cellConfig()), std::invalid_argument);
}

}  // namespace
