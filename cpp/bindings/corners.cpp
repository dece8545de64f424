// Bindings for assys/css_corners.hpp: CssParams and the detector, images zero-copy.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <opencv2/core.hpp>

#include <sstream>
#include <stdexcept>
#include <string>

#include "assys/css_corners.hpp"

namespace py = pybind11;

namespace {

using Image = py::array_t<uint8_t, py::array::c_style>;

// Every CssParams field once: name and member, for the keyword constructor, properties and dict.
#define ASSYS_CSS_FIELDS(X) \
  X(canny_sigma)            \
  X(canny_high)             \
  X(canny_low)              \
  X(canny_low_percentile)   \
  X(gap_size)               \
  X(min_curve_length_ratio) \
  X(loop_end_distance)      \
  X(sigma)                  \
  X(gaussian_die_off)       \
  X(curvature_quantum)      \
  X(round_corner_ratio)     \
  X(max_corner_angle)       \
  X(endpoints)              \
  X(endpoint_min_distance)  \
  X(t_junctions)            \
  X(t_junction_radius)      \
  X(subpixel)               \
  X(subpixel_arm_length)    \
  X(subpixel_arm_skip)      \
  X(subpixel_max_residual)  \
  X(subpixel_half_window)   \
  X(subpixel_zero_zone)     \
  X(subpixel_max_shift)

template <class T>
void assignField(T& field, const char* name, py::handle value) {
  if constexpr (std::is_same_v<T, bool>) {
    if (!py::isinstance<py::bool_>(value))
      throw py::type_error(std::string("CssParams.") + name + " must be a bool");
  } else if constexpr (std::is_integral_v<T>) {
    if (py::isinstance<py::bool_>(value) || !py::isinstance<py::int_>(value))
      throw py::type_error(std::string("CssParams.") + name + " must be an int");
  } else {
    if (py::isinstance<py::bool_>(value) ||
        !(py::isinstance<py::float_>(value) || py::isinstance<py::int_>(value)))
      throw py::type_error(std::string("CssParams.") + name + " must be a number");
  }
  field = value.cast<T>();
}

assys::CssParams paramsFromKwargs(const py::kwargs& kwargs) {
  assys::CssParams params;
  for (auto item : kwargs) {
    const std::string key = py::str(item.first);
    bool known = false;
#define ASSYS_ASSIGN(name)                        \
  if (key == #name) {                             \
    assignField(params.name, #name, item.second); \
    known = true;                                 \
  }
    ASSYS_CSS_FIELDS(ASSYS_ASSIGN)
#undef ASSYS_ASSIGN
    if (!known) throw py::type_error("CssParams got an unknown parameter '" + key + "'");
  }
  try {
    params.validate();
  } catch (const std::invalid_argument& e) {
    throw py::value_error(e.what());
  }
  return params;
}

py::dict paramsToDict(const assys::CssParams& params) {
  py::dict d;
#define ASSYS_TO_DICT(name) d[#name] = params.name;
  ASSYS_CSS_FIELDS(ASSYS_TO_DICT)
#undef ASSYS_TO_DICT
  return d;
}

// A cv::Mat view on a uint8 HxW or HxWx3 array (no copy).
cv::Mat imageView(const Image& image) {
  const py::buffer_info info = image.request();
  const bool grey = info.ndim == 2;
  const bool colour = info.ndim == 3 && info.shape[2] == 3;
  if (!grey && !colour) {
    std::ostringstream s;
    s << "image must be uint8 HxW (grey) or HxWx3 (BGR), got shape (";
    for (py::ssize_t i = 0; i < info.ndim; ++i) s << (i ? ", " : "") << info.shape[i];
    s << (info.ndim == 1 ? ",)" : ")");
    throw py::value_error(s.str());
  }
  const int rows = static_cast<int>(info.shape[0]);
  const int cols = static_cast<int>(info.shape[1]);
  if (rows == 0 || cols == 0) return cv::Mat();
  return cv::Mat(rows, cols, grey ? CV_8UC1 : CV_8UC3, const_cast<void*>(info.ptr));
}

cv::Rect roiFromObject(const py::object& roi) {
  if (roi.is_none()) return cv::Rect();
  py::sequence seq;
  try {
    seq = roi.cast<py::sequence>();
  } catch (const py::cast_error&) {
    throw py::type_error("roi must be None or (x, y, width, height) in pixels");
  }
  if (py::len(seq) != 4) throw py::value_error("roi must be (x, y, width, height) in pixels");
  int v[4];
  for (int i = 0; i < 4; ++i) {
    py::object entry = seq[i];
    if (py::isinstance<py::bool_>(entry) || !PyIndex_Check(entry.ptr()))
      throw py::type_error("roi entries must be integers (x, y, width, height) in pixels");
    v[i] = py::reinterpret_steal<py::int_>(PyNumber_Index(entry.ptr())).cast<int>();
  }
  if (v[2] <= 0 || v[3] <= 0)
    throw py::value_error("roi width and height must be positive, got (" + std::to_string(v[2]) + ", " +
                          std::to_string(v[3]) + ")");
  return cv::Rect(v[0], v[1], v[2], v[3]);
}

py::array_t<double> toArray(const std::vector<cv::Point2d>& corners) {
  py::array_t<double> out({static_cast<py::ssize_t>(corners.size()), static_cast<py::ssize_t>(2)});
  auto view = out.mutable_unchecked<2>();
  for (size_t i = 0; i < corners.size(); ++i) {
    view(i, 0) = corners[i].x;
    view(i, 1) = corners[i].y;
  }
  return out;
}

}  // namespace

void register_corners(py::module_& m) {
  py::class_<assys::CssParams> cls(m, "CssParams",
                                   "Parameters of the He & Yung CSS corner detector; defaults are "
                                   "the MATLAB reference's. Construct with keywords.");
  cls.def(py::init(&paramsFromKwargs));
#define ASSYS_PROPERTY(name) cls.def_readwrite(#name, &assys::CssParams::name);
  ASSYS_CSS_FIELDS(ASSYS_PROPERTY)
#undef ASSYS_PROPERTY
  cls.def("to_dict", &paramsToDict, "All parameters as a dict (keyword arguments of CssParams).")
      .def(
          "validate",
          [](const assys::CssParams& p) {
            try {
              p.validate();
            } catch (const std::invalid_argument& e) {
              throw py::value_error(e.what());
            }
          },
          "Raise ValueError naming the first out-of-range parameter.")
      .def("__repr__", &assys::CssParams::toString)
      .def("__eq__",
           [](const assys::CssParams& a, const py::object& b) {
             if (!py::isinstance<assys::CssParams>(b)) return false;
             return paramsToDict(a).equal(paramsToDict(b.cast<assys::CssParams>()));
           })
      .def("__copy__", [](const assys::CssParams& p) { return p; })
      .def("__deepcopy__", [](const assys::CssParams& p, py::dict) { return p; });
  cls.attr("__hash__") = py::none();

  m.def(
      "detect_corners_css",
      [](const Image& image, const assys::CssParams& params, const py::object& roi) {
        const cv::Mat view = imageView(image);
        const cv::Rect window = roiFromObject(roi);
        std::vector<cv::Point2d> corners;
        try {
          py::gil_scoped_release nogil;
          corners = assys::detectCornersCss(view, params, window);
        } catch (const std::invalid_argument& e) {
          throw py::value_error(e.what());
        } catch (const cv::Exception& e) {
          throw std::runtime_error(std::string("detect_corners_css: OpenCV failed: ") + e.what());
        }
        return toArray(corners);
      },
      py::arg("image").noconvert(), py::arg("params"), py::arg("roi") = py::none(),
      "He & Yung CSS corners of a uint8 HxW grey or HxWx3 BGR image; (N, 2) float64 (x, y) "
      "pixels of the full image. roi: None or (x, y, width, height).");

  m.def(
      "detect_edges_css",
      [](const Image& image, const assys::CssParams& params) {
        const cv::Mat view = imageView(image);
        if (view.empty() || view.type() != CV_8UC1)
          throw py::value_error("detect_edges_css: image must be a non-empty uint8 HxW grey image");
        py::array_t<uint8_t> out({static_cast<py::ssize_t>(view.rows), static_cast<py::ssize_t>(view.cols)});
        cv::Mat edges(view.rows, view.cols, CV_8UC1, out.mutable_data());
        try {
          py::gil_scoped_release nogil;
          cv::Mat computed;
          assys::detectEdgesCss(view, params, computed);
          computed.copyTo(edges);
        } catch (const std::invalid_argument& e) {
          throw py::value_error(e.what());
        }
        return out;
      },
      py::arg("image").noconvert(), py::arg("params"),
      "Stage 1 of the detector: the binary edge map (uint8 HxW, 0/255) of a grey image.");
}
