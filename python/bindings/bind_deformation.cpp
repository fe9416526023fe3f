// SPDX-License-Identifier: MIT
// facecap_pcl bindings: the deformation building blocks.
#include <pybind11/eigen.h>
#include <pybind11/stl.h>

#include "bind_util.h"
#include "bindings.h"
#include "facecap_pcl/deformation.h"
#include "facecap_pcl/rigid_fit.h"
#include "numpy_take.h"

namespace py = pybind11;

namespace facecap_pcl {
namespace bindings {
namespace {

RowMatrixX3d points(const py::object& obj, const char* what) {
    auto a = as_points(obj, 2, 3, what, "(n, 3)");
    RowMatrixX3d m(a.shape(0), 3);
    std::copy_n(a.data(), a.size(), m.data());
    return m;
}

}  // namespace

void bind_deformation(py::module_& m) {
    py::class_<RigidTransform>(m, "RigidTransform", "x -> rotation @ x + translation.")
            .def(py::init<>())
            .def_readwrite("rotation", &RigidTransform::rotation)
            .def_readwrite("translation", &RigidTransform::translation)
            .def(
                    "apply",
                    [](const RigidTransform& t, const py::object& x) {
                        const RowMatrixX3d p = points(x, "points");
                        RowMatrixX3d out = (p * t.rotation.transpose()).rowwise() + t.translation.transpose();
                        return out;
                    },
                    py::arg("points"), "Transform (n, 3) points.");
    m.def(
            "horn_fit",
            [](const py::object& src, const py::object& dst, const py::object& weights) {
                Eigen::VectorXd w;
                if (!weights.is_none()) w = weights.cast<Eigen::VectorXd>();
                return horn_fit(points(src, "src"), points(dst, "dst"), w);
            },
            py::arg("src"), py::arg("dst"), py::arg("weights") = py::none(),
            "Horn 1987 absolute orientation (unit quaternions): the rigid transform taking src onto dst.");

    py::class_<QuadraticDeformation>(m, "QuadraticDeformation",
                                     "x = R (c + u + L u + Q f(u)) + t, u = q - c (Park & Hodgins 2006).")
            .def(py::init<>())
            .def_readwrite("rigid", &QuadraticDeformation::rigid)
            .def_readwrite("centroid", &QuadraticDeformation::centroid)
            .def_readwrite("linear", &QuadraticDeformation::linear)
            .def_readwrite("quadratic", &QuadraticDeformation::quadratic)
            .def(
                    "apply",
                    [](const QuadraticDeformation& d, const py::object& q) {
                        const RowMatrixX3d p = points(q, "points");
                        RowMatrixX3d out(p.rows(), 3);
                        for (Eigen::Index k = 0; k < p.rows(); ++k)
                            out.row(k) = d.apply(p.row(k).transpose()).transpose();
                        return out;
                    },
                    py::arg("points"));
    py::class_<QuadraticFitOptions> qo(m, "QuadraticFitOptions");
    def_kwargs_init(qo);
    qo.def_readwrite("regularization", &QuadraticFitOptions::regularization)
            .def_readwrite("robust_scale", &QuadraticFitOptions::robust_scale)
            .def_readwrite("max_iterations", &QuadraticFitOptions::max_iterations)
            .def_readwrite("fit_quadratic", &QuadraticFitOptions::fit_quadratic);
    py::class_<QuadraticFitSummary>(m, "QuadraticFitSummary")
            .def_readonly("status", &QuadraticFitSummary::status)
            .def_readonly("iterations", &QuadraticFitSummary::iterations)
            .def_readonly("initial_cost", &QuadraticFitSummary::initial_cost)
            .def_readonly("final_cost", &QuadraticFitSummary::final_cost)
            .def_readonly("rms_residual", &QuadraticFitSummary::rms_residual)
            .def("__repr__", [](py::object self) {
                return repr_fields(self, "QuadraticFitSummary", {"status", "iterations", "final_cost", "rms_residual"});
            });
    py::class_<QuadraticFitResult>(m, "QuadraticFitResult")
            .def_readonly("deformation", &QuadraticFitResult::deformation)
            .def_readonly("summary", &QuadraticFitResult::summary);
    m.def(
            "fit_quadratic",
            [](const py::object& ref, const py::object& cur, const py::object& weights,
               const QuadraticDeformation* init, const QuadraticFitOptions& options) {
                Eigen::VectorXd w;
                if (!weights.is_none()) w = weights.cast<Eigen::VectorXd>();
                const RowMatrixX3d r = points(ref, "ref"), c = points(cur, "cur");
                py::gil_scoped_release release;
                return fit_quadratic(r, c, w, init, options);
            },
            py::arg("ref"), py::arg("cur"), py::arg("weights") = py::none(), py::arg("init") = nullptr,
            py::arg("options") = QuadraticFitOptions(),
            "Rigid + quadratic deformation of a region refined with Ceres (robust loss, pull to identity).");
    py::class_<RbfInterpolant>(m, "RbfInterpolant",
                               "Biharmonic RBF (phi = r), with an affine term unless affine=False; factored once.")
            .def(py::init([](const py::object& centers, bool affine, double smoothing) {
                     return RbfInterpolant(points(centers, "centers"), affine, smoothing);
                 }),
                 py::arg("centers"), py::arg("affine") = true, py::arg("smoothing") = 0.0)
            .def(
                    "solve", [](const RbfInterpolant& r, const py::object& v) { return r.solve(points(v, "values")); },
                    py::arg("values"))
            .def(
                    "evaluate",
                    [](const RbfInterpolant& r, const py::object& p, const Eigen::MatrixX3d& coef) {
                        return r.evaluate(points(p, "points"), coef);
                    },
                    py::arg("points"), py::arg("coefficients"))
            .def_property_readonly("num_centers", &RbfInterpolant::num_centers)
            .def_property_readonly("affine", &RbfInterpolant::affine);
}

}  // namespace bindings
}  // namespace facecap_pcl
