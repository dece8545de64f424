// Bindings for assys/triangulation.hpp. The batch call converts everything first, then
// releases the GIL for the C++ work.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "assys/triangulation.hpp"

namespace py = pybind11;

void register_triangulation(py::module_& m) {
  m.def(
      "triangulate",
      [](const std::vector<assys::CameraModel>& cameras, const std::vector<assys::RowMatrixX2d>& pixels,
         bool undistort) {
        if (cameras.size() != pixels.size())
          throw py::value_error("need one pixel array per camera, got " + std::to_string(pixels.size()) +
                                " for " + std::to_string(cameras.size()) + " cameras");
        assys::TriangulationResult r;
        {
          py::gil_scoped_release nogil;
          r = assys::triangulateCameras(cameras, pixels, undistort);
        }
        const auto n = static_cast<py::ssize_t>(r.valid.size());
        py::array_t<bool> in_front(n), valid(n);
        auto f = in_front.mutable_unchecked<1>();
        auto v = valid.mutable_unchecked<1>();
        for (py::ssize_t i = 0; i < n; ++i) {
          f(i) = r.in_front[i] != 0;
          v(i) = r.valid[i] != 0;
        }
        return py::make_tuple(r.points, r.reprojection_error, in_front, valid);
      },
      py::arg("cameras"), py::arg("pixels"), py::arg("undistort") = true,
      "N-view DLT: (points (N,3), reprojection_error (N,V), in_front (N,), valid (N,)).");
}
