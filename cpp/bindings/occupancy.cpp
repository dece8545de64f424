// Bindings for assys/occupancy.hpp. Label images are taken zero-copy (uint8, C-contiguous, no
// conversion); result grids are handed to numpy without a copy. std::invalid_argument from the
// core becomes ValueError.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <memory>
#include <string>

#include "assys/occupancy.hpp"

namespace py = pybind11;

namespace {

// A numpy array of shape `shape` owning the vector's buffer.
py::array_t<uint8_t> toArray(std::vector<uint8_t>&& data, const Eigen::Vector3i& shape) {
  auto* owner = new std::vector<uint8_t>(std::move(data));
  py::capsule free_when_done(owner, [](void* p) { delete static_cast<std::vector<uint8_t>*>(p); });
  return py::array_t<uint8_t>({shape.x(), shape.y(), shape.z()}, owner->data(), free_when_done);
}

py::array_t<int32_t> toArray(std::vector<int32_t>&& data, const Eigen::Vector3i& shape) {
  auto* owner = new std::vector<int32_t>(std::move(data));
  py::capsule free_when_done(owner, [](void* p) { delete static_cast<std::vector<int32_t>*>(p); });
  return py::array_t<int32_t>({shape.x(), shape.y(), shape.z()}, owner->data(), free_when_done);
}

template <class T>
py::array_t<T> gridOf(const assys::OccupancyGrid& g, T (*value)(const assys::OccupancyGrid&, int64_t, int),
                      int c) {
  const Eigen::Vector3i s = g.shape();
  py::array_t<T> out({s.x(), s.y(), s.z()});
  T* p = out.mutable_data();
  for (int64_t v = 0; v < g.voxelCount(); ++v) p[v] = value(g, v, c);
  return out;
}

void checkCamera(const assys::OccupancyGrid& g, int c) {
  if (c < 0 || c >= g.cameraCount())
    throw py::value_error("camera index must be in [0, " + std::to_string(g.cameraCount()) + "), got " +
                          std::to_string(c));
}

py::tuple update(const assys::OccupancyGrid& g, const py::sequence& labels, const py::sequence& capsules) {
  std::vector<py::array> keep;  // the arrays stay referenced while the GIL is released
  std::vector<cv::Mat> mats;
  for (size_t c = 0; c < labels.size(); ++c) {
    py::object item = labels[c];
    if (!py::isinstance<py::array>(item))
      throw py::value_error("labels[" + std::to_string(c) + "] must be a numpy uint8 array, got " +
                            std::string(py::str(py::type::of(item).attr("__name__"))));
    auto arr = py::reinterpret_borrow<py::array>(item);
    if (!arr.dtype().is(py::dtype::of<uint8_t>()) || arr.ndim() != 2 || !(arr.flags() & py::array::c_style))
      throw py::value_error(
          "labels[" + std::to_string(c) + "] must be a C-contiguous uint8 HxW array, got dtype " +
          std::string(py::str(arr.dtype())) + " with " + std::to_string(arr.ndim()) + " dimensions");
    mats.emplace_back(static_cast<int>(arr.shape(0)), static_cast<int>(arr.shape(1)), CV_8UC1,
                      const_cast<void*>(arr.data()));
    keep.push_back(arr);
  }
  std::vector<assys::RobotCapsule> caps;
  for (size_t i = 0; i < capsules.size(); ++i) {
    py::sequence item = capsules[i].cast<py::sequence>();
    if (item.size() != 3)
      throw py::value_error("robot capsule " + std::to_string(i) + " must be (p0_mm, p1_mm, radius_mm)");
    assys::RobotCapsule k;
    k.p0_mm = item[0].cast<Eigen::Vector3d>();
    k.p1_mm = item[1].cast<Eigen::Vector3d>();
    k.radius_mm = item[2].cast<double>();
    caps.push_back(k);
  }
  assys::OccupancyResult result;
  {
    py::gil_scoped_release nogil;
    g.update(mats, caps, &result);
  }
  py::list clusters;
  for (const assys::VoxelCluster& cl : result.clusters) {
    py::dict d;
    d["voxel_count"] = cl.voxel_count;
    d["volume_mm3"] = cl.volume_mm3;
    d["box_center_mm"] = cl.box_center_mm;
    d["box_size_mm"] = cl.box_size_mm;
    d["box_yaw_deg"] = cl.box_yaw_deg;
    d["index_min"] = py::make_tuple(cl.index_min.x(), cl.index_min.y(), cl.index_min.z());
    d["index_max"] = py::make_tuple(cl.index_max.x(), cl.index_max.y(), cl.index_max.z());
    d["seen"] = cl.seen;
    d["touches_robot"] = cl.touches_robot;
    d["touches_blind"] = cl.touches_blind;
    clusters.append(d);
  }
  py::dict timings;
  timings["distance"] = result.timings.distance_ms;
  timings["robot"] = result.timings.robot_ms;
  timings["free"] = result.timings.free_ms;
  timings["evidence"] = result.timings.evidence_ms;
  timings["clusters"] = result.timings.cluster_ms;
  timings["total"] = result.timings.total_ms;
  return py::make_tuple(toArray(std::move(result.grid), g.shape()),
                        toArray(std::move(result.evidence), g.shape()), clusters, timings,
                        toArray(std::move(result.cluster_id), g.shape()));
}

}  // namespace

void register_occupancy(py::module_& m) {
  py::class_<assys::OccupancyGrid>(m, "OccupancyGrid",
                                   "Conservative voxel occupancy of a guarded volume from per-pixel labels.")
      .def(py::init([](const std::vector<assys::CameraModel>& cameras, const Eigen::Vector3d& min_mm,
                       const Eigen::Vector3d& max_mm, double voxel_mm, double margin_px) {
             assys::OccupancyConfig config;
             config.min_mm = min_mm;
             config.max_mm = max_mm;
             config.voxel_mm = voxel_mm;
             config.margin_px = margin_px;
             py::gil_scoped_release nogil;
             return std::make_unique<assys::OccupancyGrid>(cameras, config);
           }),
           py::arg("cameras"), py::arg("min_mm"), py::arg("max_mm"), py::arg("voxel_mm") = 20.0,
           py::arg("margin_px") = 1.0)
      .def_property_readonly("shape",
                             [](const assys::OccupancyGrid& g) {
                               return py::make_tuple(g.shape().x(), g.shape().y(), g.shape().z());
                             })
      .def_property_readonly("origin_mm", [](const assys::OccupancyGrid& g) { return g.config().min_mm; })
      .def_property_readonly("voxel_mm", [](const assys::OccupancyGrid& g) { return g.config().voxel_mm; })
      .def_property_readonly("margin_px", [](const assys::OccupancyGrid& g) { return g.config().margin_px; })
      .def_property_readonly("n_cameras", &assys::OccupancyGrid::cameraCount)
      .def_property_readonly("saturation_px", &assys::OccupancyGrid::saturationPx)
      .def_property_readonly("coverage",
                             [](const assys::OccupancyGrid& g) {
                               std::vector<uint8_t> copy = g.coverage();
                               return toArray(std::move(copy), g.shape());
                             })
      .def(
          "pixel_table",
          [](const assys::OccupancyGrid& g, int c) {
            checkCamera(g, c);
            return gridOf<int32_t>(
                g, [](const assys::OccupancyGrid& gg, int64_t v, int cc) { return gg.pixelIndex(cc, v); }, c);
          },
          py::arg("camera"), "Flat pixel index (y * width + x) of each voxel centre, -1 where not in view.")
      .def(
          "threshold_table",
          [](const assys::OccupancyGrid& g, int c) {
            checkCamera(g, c);
            return gridOf<int32_t>(
                g,
                [](const assys::OccupancyGrid& gg, int64_t v, int cc) { return gg.squaredThreshold(cc, v); },
                c);
          },
          py::arg("camera"),
          "Squared-distance threshold per voxel (free iff D^2 > it), -1 where not in view.")
      .def("update", &update, py::arg("labels"), py::arg("robot_capsules") = py::list(),
           "labels: one uint8 HxW array per camera -> (grid, evidence, clusters, timings_ms, cluster_id).");
}
