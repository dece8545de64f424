// Bindings for assys/matching.hpp.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "assys/matching.hpp"

namespace py = pybind11;
using RowMatrixX2d = Eigen::Matrix<double, -1, 2, Eigen::RowMajor>;

namespace {
py::tuple toArrays(const std::vector<assys::ViewMatch>& matches, int n_views) {
  py::array_t<int32_t> index({static_cast<py::ssize_t>(matches.size()), static_cast<py::ssize_t>(n_views)});
  py::array_t<double> cost(static_cast<py::ssize_t>(matches.size()));
  auto idx = index.mutable_unchecked<2>();
  auto c = cost.mutable_unchecked<1>();
  for (size_t m = 0; m < matches.size(); ++m) {
    for (int v = 0; v < n_views; ++v) idx(m, v) = matches[m].index[v];
    c(m) = matches[m].cost_px;
  }
  return py::make_tuple(index, cost);
}
}  // namespace

void register_matching(py::module_& m) {
  py::class_<assys::MatchOptions>(m, "MatchOptions")
      .def(py::init<>())
      .def_readwrite("tol_px", &assys::MatchOptions::tol_px)
      .def_readwrite("min_sin_angle", &assys::MatchOptions::min_sin_angle)
      .def_readwrite("ambiguity_ratio", &assys::MatchOptions::ambiguity_ratio)
      .def_readwrite("ambiguity_margin_px", &assys::MatchOptions::ambiguity_margin_px)
      .def_readwrite("min_views", &assys::MatchOptions::min_views);

  py::class_<assys::ViewMatcher>(m, "ViewMatcher", "Epipolar N-view corner matcher for fixed cameras.")
      .def(py::init<std::vector<assys::CameraModel>>(), py::arg("cameras"))
      .def_property_readonly("num_views", &assys::ViewMatcher::numViews)
      .def("fundamental", &assys::ViewMatcher::fundamental, py::arg("i"), py::arg("j"))
      .def(
          "match",
          [](const assys::ViewMatcher& self, const std::vector<RowMatrixX2d>& corners,
             const assys::MatchOptions& options, bool undistort) {
            if (static_cast<int>(corners.size()) != self.numViews())
              throw py::value_error("need one corner array per camera: " + std::to_string(self.numViews()) +
                                    " cameras, " + std::to_string(corners.size()) + " arrays");
            std::vector<assys::ViewMatch> matches;
            {
              py::gil_scoped_release nogil;
              matches = undistort ? self.match(corners, options) : self.matchIdeal(corners, options);
            }
            return toArrays(matches, self.numViews());
          },
          py::arg("corners"), py::arg("options") = assys::MatchOptions(), py::arg("undistort") = true,
          "-> (index (M, n_views) int32, -1 = no match; cost_px (M,)).");
}
