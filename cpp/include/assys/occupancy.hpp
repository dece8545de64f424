// Conservative voxel occupancy of the guarded volume from per-pixel labels of all cameras
// (issue 12, part 2).
//
// Deviation from the chapter: the chapter (section 3.3) reconstructs one box from matched
// corners and never asks what the cameras did NOT see. This module is the safety net beside the
// corner pipeline: space counts as empty only where some camera proves it empty ("unseen =
// occupied"), in the spirit of space carving / visual hulls (Laurentini, "The visual hull concept
// for silhouette-based image understanding", PAMI 1994), but conservative in every step that
// rounds: discs instead of exact voxel footprints, thresholds rounded up, distortion folds and
// image borders treated as not seen.
//
// Grid: voxel (ix, iy, iz) is the cube [o + (i, j, k) s, o + (i+1, j+1, k+1) s], o = min_mm,
// s = voxel_mm, n = ceil((max_mm - min_mm) / s) per axis (the grid may extend past max_mm by less
// than one voxel). Flat index = (ix * ny + iy) * nz + iz (C order of an (nx, ny, nz) array).
//
// At construction, per camera and voxel: u = distorted projection of the voxel centre,
// p = round(u) its pixel, r = max over the 8 cube corners of |proj(corner) - u| + margin_px, and
// the disc threshold T = r + sqrt(2)/2 + |u - p|. The voxel is "in view" of the camera when all
// 8 corners lie in front of it inside the lens' valid (non-folding) radius, every pixel centre
// within T of p lies in the image and T <= kMaxDiscPx. Stored: p as a flat pixel index and the
// integer threshold floor(T^2) on squared pixel distances (rounded up when it needs more bits
// than are left), packed in one uint32. D^2 is an integer, so D^2 > floor(T^2) iff D > T.
// coverage = number of cameras that have the voxel in view; coverage 0 = BLIND (static).
//
// Per set of labels (PixelLabel codes of change_detection.hpp: 0 BACKGROUND, 1 FOREGROUND,
// 2 SHADOW, 3 UNKNOWN):
//   1. Per camera, the exact squared Euclidean distance D^2 from every pixel centre to the
//      nearest NOT-FREE pixel centre (FOREGROUND or UNKNOWN), saturated above the largest
//      threshold: separable transform (1D column distances, then a row minimum over
//      dx^2 + g(x + dx)^2 within the saturation radius; exact below saturation, see .cpp).
//   2. ROBOT: voxels whose centre lies inside a padded arm capsule (not BLIND ones).
//   3. FREE iff some camera has the voxel in view and D^2(p) > T^2 there, i.e. every pixel whose
//      square meets the disc of radius r around u is BACKGROUND or SHADOW. Cameras are tried in
//      turn (the one that proved the previous voxel first); a voxel proven free is not looked at
//      again. Accelerated, with an identical result, by 4x4x4 blocks (tested on a 4x4-pooled
//      not-free image) and 2x2x2 sub-blocks (exact D^2) whose discs hold all their voxels' discs;
//      blocks whose voxel pixels all lie in not-free regions of every camera skip the tests.
//   4. Everything else OCCUPIED. evidence = number of cameras (in view) whose label at p is
//      FOREGROUND, computed for OCCUPIED voxels (0 for FREE, ROBOT and BLIND ones).
//   5. Clusters: 26-connected components of OCCUPIED voxels (union-find over z runs), each with
//      a conservative z-rotated box: yaw from cv::minAreaRect of the footprint cells' corners,
//      extents recomputed exactly along those axes, so the box contains every voxel cube of the
//      cluster; z from the lowest to the highest voxel face.
//
// Safety argument (why a voxel containing any point X of an obstacle is never FREE).
// Assumptions:
//   (A1) Labels are correct: every pixel whose square contains the image of a point of an
//        obstacle that the camera can see, or of the arm, is FOREGROUND or UNKNOWN (never
//        BACKGROUND / SHADOW); SHADOW is only given where the ray really reaches the background.
//   (A2) Calibration is within its uncertainty: the true image of any point differs from the
//        modelled one by at most margin_px (margin_px would also absorb the curvature of the lens
//        distortion across one voxel; on the cell's rig no point of 9x9 samples per face of 9,000
//        random 20 mm voxels projected beyond the corner radius).
//   (A3) The background surface (floor, fixtures learnt into the background model) lies behind
//        the guarded volume along every ray: no static object inside the volume hides part of
//        it. A background pixel proves its ray empty only up to that surface.
// Argument. Let the voxel be FREE through camera c. Under a pinhole projection the image of the
// cube is the convex hull of its corners' images, so the modelled image u' of X lies within
// max_k |proj(corner_k) - u| of u; by (A2) the true image q lies within r of u. The pixel whose
// square contains q has its centre within sqrt(2)/2 of q, hence within T = r + sqrt(2)/2 + |u-p|
// of p, and it lies in the image (in-view test). FREE means every pixel centre within T of p is
// BACKGROUND or SHADOW (D^2(p) > T^2, exact squared distances of integer pixel offsets). But the
// ray from c to X either reaches X (X visible: that pixel is FOREGROUND or, under the arm,
// UNKNOWN by A1) or meets something nearer first: another obstacle (FOREGROUND), the arm
// (UNKNOWN), or the background surface — impossible by (A3), since X is inside the volume. So
// that pixel is not free: contradiction. Every rounding above (thresholds rounded up, discs around the
// cube's image, saturation) only makes FREE harder to reach. What this does NOT cover: wrong
// labels (an obstacle that change detection calls background), calibration worse than margin_px,
// static occluders inside the volume, and obstacle parts inside the padded arm capsules (ROBOT
// voxels hide them; clusters next to ROBOT voxels are flagged touches_robot).
#pragma once

#include <opencv2/core.hpp>

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "assys/camera.hpp"

namespace assys {

enum class VoxelState : uint8_t { kFree = 0, kOccupied = 1, kRobot = 2, kBlind = 3 };

struct OccupancyConfig {
  Eigen::Vector3d min_mm = Eigen::Vector3d::Zero();  // lower corner of the guarded volume, world frame
  Eigen::Vector3d max_mm = Eigen::Vector3d::Zero();  // upper corner (exclusive bound, rounded up to voxels)
  double voxel_mm = 20.0;                            // edge of a cubic voxel
  double margin_px = 1.0;                            // calibration (and label) uncertainty in pixels
  // Throws std::invalid_argument naming the bad field.
  void validate() const;
};

// Largest disc threshold T (px) a voxel may have and still count as in view of a camera: a voxel
// that close to a camera is left to the others (unseen by this one, i.e. conservative).
constexpr double kMaxDiscPx = 126.0;

// A link of the arm as a padded capsule: every point within radius_mm of the segment p0-p1.
struct RobotCapsule {
  Eigen::Vector3d p0_mm = Eigen::Vector3d::Zero();
  Eigen::Vector3d p1_mm = Eigen::Vector3d::Zero();
  double radius_mm = 0.0;
};

// One 26-connected component of OCCUPIED voxels.
struct VoxelCluster {
  int voxel_count = 0;
  double volume_mm3 = 0.0;                                  // voxel_count * voxel_mm^3
  Eigen::Vector3d box_center_mm = Eigen::Vector3d::Zero();  // conservative z-rotated box, world frame
  Eigen::Vector3d box_size_mm = Eigen::Vector3d::Zero();    // along the box's own x, y, z
  double box_yaw_deg = 0.0;                                 // rotation about world z, in [-45, 45)
  Eigen::Vector3i index_min = Eigen::Vector3i::Zero();      // inclusive voxel index bounds
  Eigen::Vector3i index_max = Eigen::Vector3i::Zero();
  bool seen = false;           // some voxel has evidence > 0 (some camera sees FOREGROUND there)
  bool touches_robot = false;  // 26-adjacent to a ROBOT voxel
  bool touches_blind = false;  // 26-adjacent to a BLIND voxel: the obstacle may extend into it
};

struct OccupancyTimings {
  double distance_ms = 0, robot_ms = 0, free_ms = 0, evidence_ms = 0, cluster_ms = 0, total_ms = 0;
};

struct OccupancyResult {
  std::vector<uint8_t> grid;           // VoxelState per voxel, flat index as above
  std::vector<uint8_t> evidence;       // cameras seeing FOREGROUND at the voxel (OCCUPIED voxels only)
  std::vector<VoxelCluster> clusters;  // largest first
  std::vector<int32_t> cluster_id;     // per voxel: 1 + its cluster's index in clusters, 0 = none
  OccupancyTimings timings;
};

// The guarded volume seen by fixed cameras: tables built once, update() per set of labels.
// update() is const and keeps no state: safe to call from several threads.
class OccupancyGrid {
 public:
  // Throws std::invalid_argument on a bad config, no cameras, or a camera image too large.
  OccupancyGrid(std::vector<CameraModel> cameras, const OccupancyConfig& config);

  const OccupancyConfig& config() const { return config_; }
  const Eigen::Vector3i& shape() const { return shape_; }
  int64_t voxelCount() const { return n_voxels_; }
  int cameraCount() const { return static_cast<int>(cameras_.size()); }
  const std::vector<CameraModel>& cameras() const { return cameras_; }
  int64_t flatIndex(int ix, int iy, int iz) const {
    return (int64_t(ix) * shape_.y() + iy) * shape_.z() + iz;
  }
  Eigen::Vector3d voxelCenter(int ix, int iy, int iz) const;
  // Cameras that have each voxel in view (flat index).
  const std::vector<uint8_t>& coverage() const { return coverage_; }
  // Flat pixel index (y * width + x) of voxel v's centre in camera c, or -1 when not in view.
  int32_t pixelIndex(int camera, int64_t voxel) const;
  // The integer threshold on squared pixel distances: free in camera c iff D^2(p) > this.
  // -1 when not in view.
  int32_t squaredThreshold(int camera, int64_t voxel) const;
  // Distances are computed exactly up to this many pixels (one more than the largest threshold).
  int saturationPx() const { return saturation_px_; }

  // @param labels    one uint8 H x W image per camera (CV_8UC1, the camera's size), codes 0..3
  // @param capsules  padded arm capsules, world frame (may be empty)
  // @param result    output; its buffers are reused when the sizes match
  // Throws std::invalid_argument naming the camera on a wrong count, size, type or label value.
  void update(const std::vector<cv::Mat>& labels, const std::vector<RobotCapsule>& capsules,
              OccupancyResult* result) const;

 private:
  OccupancyConfig config_;
  std::vector<CameraModel> cameras_;
  Eigen::Vector3i shape_ = Eigen::Vector3i::Zero();
  int64_t n_voxels_ = 0;
  // Per camera: (pixel << shift_bits) | threshold code, or kNotInView.
  std::vector<std::vector<uint32_t>> table_;
  std::vector<int> pixel_shift_;      // bits of the threshold code (low bits) per camera
  std::vector<int> threshold_shift_;  // threshold = code << threshold_shift_
  int saturation_px_ = 1;             // S: D is only needed below S, S^2 > every threshold
  std::vector<uint8_t> coverage_;
  std::vector<uint8_t> initial_state_;  // BLIND where coverage is 0, else OCCUPIED
  std::vector<uint8_t> blind_columns_;  // per (ix, iy): the column holds a BLIND voxel
  // Blocks of kBlock^3 voxels, per camera: pooled cell (or -1) and squared threshold in cells
  // covering every voxel disc of the block (see .cpp): one test frees a whole block.
  static constexpr int kBlock = 4;
  static constexpr int kPool = 4;  // block tests use the not-free image pooled by kPool x kPool
  int block_saturation_ = 1;       // saturation of the pooled distances, in cells
  Eigen::Vector3i blocks_ = Eigen::Vector3i::Zero();
  std::vector<std::vector<int32_t>> block_pixel_;
  std::vector<std::vector<uint32_t>> block_threshold_;
  // Per camera and block: squared radius in cells within which no cell may hold a free pixel
  // for every voxel of the block to fail in that camera (blocks inside silhouettes skip tests).
  std::vector<std::vector<uint32_t>> block_reject_;
  int reject_saturation_ = 1;
  // Sub-blocks of 2x2x2 voxels, per camera, packed like the voxel table (exact D^2).
  Eigen::Vector3i sub_blocks_ = Eigen::Vector3i::Zero();
  std::vector<std::vector<uint32_t>> sub_block_table_;
};

}  // namespace assys
