// Bindings for assys/camera.hpp. Shapes are checked in the Python layer (assys.geometry) as
// well, but every entry point here validates too: a bad array is an exception, never a crash.
#include <pybind11/eigen.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "assys/camera.hpp"

namespace py = pybind11;
using RowMatrixX2d = Eigen::Matrix<double, -1, 2, Eigen::RowMajor>;
using RowMatrixX3d = Eigen::Matrix<double, -1, 3, Eigen::RowMajor>;

namespace {
assys::CameraModel makeCamera(const Eigen::Matrix3d& K, const Eigen::VectorXd& dist, const Eigen::Matrix3d& R,
                              const Eigen::Vector3d& t, int width, int height) {
  if (dist.size() != 5) throw py::value_error("dist must hold 5 coefficients (k1, k2, p1, p2, k3)");
  if (!K.allFinite() || !dist.allFinite() || !R.allFinite() || !t.allFinite())
    throw py::value_error("camera parameters must be finite");
  if (!(K(0, 0) > 0 && K(1, 1) > 0) || K(1, 0) != 0 || K(2, 0) != 0 || K(2, 1) != 0 || K(2, 2) != 1)
    throw py::value_error("K must be [[fx, skew, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0");
  if (!(width > 0 && height > 0)) throw py::value_error("image size must be positive");
  assys::CameraModel cam;
  cam.K = K;
  cam.dist = {dist[0], dist[1], dist[2], dist[3], dist[4]};
  cam.R = R;
  cam.t = t;
  cam.width = width;
  cam.height = height;
  return cam;
}
}  // namespace

void register_camera(py::module_& m) {
  py::class_<assys::CameraModel>(m, "CameraModel",
                                 "Pinhole camera with OpenCV-order distortion; cam_from_world pose.")
      .def(py::init(&makeCamera), py::arg("K"), py::arg("dist"), py::arg("R"), py::arg("t"), py::arg("width"),
           py::arg("height"))
      .def_property_readonly("K", [](const assys::CameraModel& c) { return c.K; })
      .def_property_readonly("dist",
                             [](const assys::CameraModel& c) {
                               Eigen::Matrix<double, 5, 1> d;
                               d << c.dist.k1, c.dist.k2, c.dist.p1, c.dist.p2, c.dist.k3;
                               return d;
                             })
      .def_property_readonly("R", [](const assys::CameraModel& c) { return c.R; })
      .def_property_readonly("t", [](const assys::CameraModel& c) { return c.t; })
      .def_property_readonly("width", [](const assys::CameraModel& c) { return c.width; })
      .def_property_readonly("height", [](const assys::CameraModel& c) { return c.height; })
      .def("projection_matrix", &assys::CameraModel::projectionMatrix)
      .def("center_in_world", &assys::CameraModel::centerInWorld)
      .def(
          "project",
          [](const assys::CameraModel& cam, const Eigen::Ref<const RowMatrixX3d>& points_world) {
            RowMatrixX2d out(points_world.rows(), 2);
            {
              py::gil_scoped_release nogil;
              assys::projectPoints(cam, points_world, out);
            }
            return out;
          },
          py::arg("points_world"), "World points (N,3) mm -> distorted pixels (N,2); NaN behind the camera.")
      .def(
          "undistort_pixels",
          [](const assys::CameraModel& cam, const Eigen::Ref<const RowMatrixX2d>& distorted,
             int max_iterations, double tolerance) {
            RowMatrixX2d out(distorted.rows(), 2);
            int failures;
            {
              py::gil_scoped_release nogil;
              failures = assys::undistortPixels(cam, distorted, out, {max_iterations, tolerance});
            }
            return py::make_tuple(out, failures);
          },
          py::arg("distorted"), py::arg("max_iterations") = 20, py::arg("tolerance") = 1e-14,
          "Distorted pixels (N,2) -> (ideal pixels (N,2), number of rows that did not converge).")
      .def(
          "distort_pixels",
          [](const assys::CameraModel& cam, const Eigen::Ref<const RowMatrixX2d>& ideal) {
            RowMatrixX2d out(ideal.rows(), 2);
            {
              py::gil_scoped_release nogil;
              assys::distortPixels(cam, ideal, out);
            }
            return out;
          },
          py::arg("ideal"), "Ideal pixels (N,2) -> distorted pixels (N,2).");

  m.def(
      "decompose_projection_matrix",
      [](const Eigen::Matrix<double, 3, 4>& P) -> py::object {
        if (!P.allFinite()) throw py::value_error("P must be finite");
        Eigen::Matrix3d K, R;
        Eigen::Vector3d t;
        if (!assys::decomposeProjectionMatrix(P, &K, &R, &t)) return py::none();
        return py::make_tuple(K, R, t);
      },
      py::arg("P"),
      "P (3,4) -> (K, R, t) with K(2,2)=1, det R = +1; None if the left 3x3 block is singular.");
}
