// Bindings for assys/change_detection.hpp: ChangeDetector, frames and labels zero-copy in, labels
// as a new uint8 array out; the Python wrapper is assys.perception.change.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <opencv2/core.hpp>

#include <cstring>
#include <sstream>
#include <stdexcept>
#include <string>

#include "assys/change_detection.hpp"

namespace py = pybind11;

namespace {

using Image = py::array_t<uint8_t, py::array::c_style>;

#define ASSYS_CHANGE_FIELDS(X) \
  X(learn_frames)              \
  X(noise_sigma)               \
  X(colour_noise_k)            \
  X(colour_abs_tol)            \
  X(colour_rel_tol)            \
  X(gain_cells_x)              \
  X(gain_cells_y)              \
  X(gain_sample_stride)        \
  X(gain_cell_outlier)         \
  X(gain_min)                  \
  X(gain_max)                  \
  X(window_radius)             \
  X(texture_noise_k)           \
  X(ncc_min)                   \
  X(cv_ratio_min)              \
  X(cv_ratio_max)              \
  X(appear_noise_k)            \
  X(shadows)                   \
  X(shadow_texture_noise_k)    \
  X(shadow_ncc_min)            \
  X(shadow_min_factor)         \
  X(shadow_max_factor)         \
  X(shadow_support)            \
  X(shadow_coarse_radius)      \
  X(shadow_fg_margin_px)       \
  X(saturation_level)          \
  X(adapt_rate)                \
  X(adapt_margin_px)

std::string shapeOf(const py::buffer_info& info) {
  std::ostringstream s;
  s << "(";
  for (py::ssize_t i = 0; i < info.ndim; ++i) s << (i ? ", " : "") << info.shape[i];
  s << (info.ndim == 1 ? ",)" : ")");
  return s.str();
}

cv::Mat frameView(const Image& frame, const assys::ChangeDetector& d, const char* what) {
  const py::buffer_info info = frame.request();
  if (info.ndim != 3 || info.shape[0] != d.rows() || info.shape[1] != d.cols() || info.shape[2] != 3)
    throw py::value_error(std::string(what) + ": frame must be a uint8 BGR array of shape (" +
                          std::to_string(d.rows()) + ", " + std::to_string(d.cols()) + ", 3), got " +
                          shapeOf(info));
  return cv::Mat(d.rows(), d.cols(), CV_8UC3, const_cast<void*>(info.ptr));
}

cv::Mat maskView(const Image& mask, const assys::ChangeDetector& d, const char* what, const char* name) {
  const py::buffer_info info = mask.request();
  if (info.ndim != 2 || info.shape[0] != d.rows() || info.shape[1] != d.cols())
    throw py::value_error(std::string(what) + ": " + name + " must be a uint8 array of shape (" +
                          std::to_string(d.rows()) + ", " + std::to_string(d.cols()) + "), got " +
                          shapeOf(info));
  return cv::Mat(d.rows(), d.cols(), CV_8UC1, const_cast<void*>(info.ptr));
}

}  // namespace

void register_change_detection(py::module_& m) {
  py::class_<assys::ChangeConfig> cfg(m, "ChangeConfig",
                                      "Thresholds of the change detector (see assys/change_detection.hpp). "
                                      "Construct with keywords.");
  cfg.def(py::init([](const py::kwargs& kwargs) {
    assys::ChangeConfig c;
    for (auto item : kwargs) {
      const std::string key = py::str(item.first);
      bool known = false;
#define ASSYS_ASSIGN(name)                                            \
  if (key == #name) {                                                 \
    c.name = item.second.cast<decltype(assys::ChangeConfig::name)>(); \
    known = true;                                                     \
  }
      ASSYS_CHANGE_FIELDS(ASSYS_ASSIGN)
#undef ASSYS_ASSIGN
      if (!known) throw py::type_error("ChangeConfig got an unknown parameter '" + key + "'");
    }
    try {
      c.validate();
    } catch (const std::invalid_argument& e) {
      throw py::value_error(e.what());
    }
    return c;
  }));
#define ASSYS_PROPERTY(name) cfg.def_readonly(#name, &assys::ChangeConfig::name);
  ASSYS_CHANGE_FIELDS(ASSYS_PROPERTY)
#undef ASSYS_PROPERTY
  cfg.def("to_dict", [](const assys::ChangeConfig& c) {
    py::dict d;
#define ASSYS_TO_DICT(name) d[#name] = c.name;
    ASSYS_CHANGE_FIELDS(ASSYS_TO_DICT)
#undef ASSYS_TO_DICT
    return d;
  });

  py::class_<assys::ChangeDetector>(m, "ChangeDetector",
                                    "Per-camera change detector: learn, classify, adapt, relearn. "
                                    "Labels: 0 background, 1 foreground, 2 shadow, 3 unknown.")
      .def(py::init([](int rows, int cols, const assys::ChangeConfig& config) {
             try {
               return assys::ChangeDetector(rows, cols, config);
             } catch (const std::invalid_argument& e) {
               throw py::value_error(e.what());
             }
           }),
           py::arg("rows"), py::arg("cols"), py::arg("config"))
      .def_property_readonly("ready", &assys::ChangeDetector::ready)
      .def_property_readonly("frames_learnt", &assys::ChangeDetector::framesLearnt)
      .def_property_readonly("noise_sigma",
                             [](const assys::ChangeDetector& d) {
                               const cv::Vec3d n = d.noiseSigma();
                               return py::make_tuple(n[0], n[1], n[2]);
                             })
      .def(
          "learn",
          [](assys::ChangeDetector& d, const Image& frame) {
            const cv::Mat f = frameView(frame, d, "learn");
            py::gil_scoped_release nogil;
            d.learn(f);
          },
          py::arg("frame").noconvert())
      .def(
          "classify",
          [](assys::ChangeDetector& d, const Image& frame, const py::object& unknown) {
            const cv::Mat f = frameView(frame, d, "classify");
            cv::Mat mask;
            Image unknown_arr;
            if (!unknown.is_none()) {
              if (!Image::check_(unknown))
                throw py::value_error("classify: unknown_mask must be a C-contiguous uint8 array or None");
              unknown_arr = py::reinterpret_borrow<Image>(unknown);
              mask = maskView(unknown_arr, d, "classify", "unknown_mask");
            }
            py::array_t<uint8_t> labels(
                {static_cast<py::ssize_t>(d.rows()), static_cast<py::ssize_t>(d.cols())});
            cv::Mat out(d.rows(), d.cols(), CV_8UC1, labels.mutable_data());
            assys::ChangeInfo info;
            try {
              py::gil_scoped_release nogil;
              d.classify(f, mask, out, info);
            } catch (const std::logic_error& e) {
              throw py::value_error(e.what());
            } catch (const cv::Exception& e) {
              throw std::runtime_error(std::string("classify: OpenCV failed: ") + e.what());
            }
            py::array_t<float> cells({static_cast<py::ssize_t>(info.gain_cells.rows),
                                      static_cast<py::ssize_t>(info.gain_cells.cols),
                                      static_cast<py::ssize_t>(3)});
            std::memcpy(cells.mutable_data(), info.gain_cells.data,
                        info.gain_cells.total() * 3 * sizeof(float));
            py::dict timings;
            timings["gain"] = info.timings.gain_ms;
            timings["structure"] = info.timings.structure_ms;
            timings["colour"] = info.timings.colour_ms;
            timings["total"] = info.timings.total_ms;
            py::dict result;
            result["labels"] = labels;
            result["gain_cells"] = cells;
            result["gain_median"] =
                py::make_tuple(info.gain_median[0], info.gain_median[1], info.gain_median[2]);
            result["gain_samples"] = info.gain_samples;
            result["gain_valid"] = info.gain_valid;
            result["timings_ms"] = timings;
            return result;
          },
          py::arg("frame").noconvert(), py::arg("unknown_mask") = py::none(),
          "Labels of a uint8 BGR frame (HxWx3) and the gain field; unknown_mask: uint8 HxW, nonzero = "
          "unknown, or None.")
      .def(
          "adapt",
          [](assys::ChangeDetector& d, const Image& frame, const Image& labels) {
            const cv::Mat f = frameView(frame, d, "adapt");
            const cv::Mat l = maskView(labels, d, "adapt", "labels");
            try {
              py::gil_scoped_release nogil;
              d.adapt(f, l);
            } catch (const std::logic_error& e) {
              throw py::value_error(e.what());
            }
          },
          py::arg("frame").noconvert(), py::arg("labels").noconvert())
      .def("relearn", &assys::ChangeDetector::relearn);
}
