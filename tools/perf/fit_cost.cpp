// SPDX-License-Identifier: MIT
// facecap_pcl profiling tool: what one rotation fit costs on real data.
//   facecap_fit_cost TAKE [STRIDE]
// Gathers the cross-covariance of every present marker's neighbourhood
// (its mesh neighbours about it, against the reference pose) at every
// STRIDE-th frame (default 7) of TAKE, then times the fits of all of them,
// batched four at a time as the stages run them (detail::fit_rotations) and
// one by one (fit_rotation), best of five passes. With the fit count of a
// clean (a library built with -DFACECAP_COUNT_FITS=ON), this gives the floor that the
// rotation fits set under its time (docs/performance.md).
#include <facecap_pcl/facecap_pcl.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <limits>
#include <vector>

#include "detail/rotations.h"

namespace {
double wall() { return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count(); }

// Prints the cost of a fit on the neighbourhoods of one frame in `stride` of
// the take at `path`. \throws on a take it cannot read or fit.
void report_fit_cost(const char* path, std::size_t stride) {
    using namespace facecap_pcl;
    const Take take = io::read(path);
    const MarkerMesh mesh = MarkerMesh::from_take(take);
    const std::vector<int> cols = mesh_to_take_columns(mesh, take);
    std::vector<Eigen::Matrix3d> hs;
    std::vector<double> bounds;
    for (std::size_t f = 0; f < take.num_frames(); f += stride)
        for (std::size_t j = 0; j < mesh.num_markers(); ++j) {
            if (!take.present(f, static_cast<std::size_t>(cols[j]))) continue;
            Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
            double g = 0.0;
            int used = 0;
            for (const int k : mesh.neighbors(j)) {
                if (!take.present(f, static_cast<std::size_t>(cols[static_cast<std::size_t>(k)]))) continue;
                const Eigen::Vector3d a =
                        (mesh.reference().row(k) - mesh.reference().row(static_cast<Eigen::Index>(j))).transpose();
                const Eigen::Vector3d b = take.at(f, static_cast<std::size_t>(cols[static_cast<std::size_t>(k)])) -
                                          take.at(f, static_cast<std::size_t>(cols[j]));
                h += a * b.transpose();
                g += a.squaredNorm() + b.squaredNorm();
                ++used;
            }
            if (used >= 2) hs.push_back(h), bounds.push_back(0.5 * g);
        }
    if (hs.empty()) throw std::invalid_argument(std::string(path) + ": no neighbourhood to fit");
    std::vector<Eigen::Matrix3d> rs(hs.size());
    std::vector<std::uint8_t> ok(hs.size());
    double batched = std::numeric_limits<double>::infinity(), single = batched, check = 0.0;
    for (int pass = 0; pass < 5; ++pass) {
        const double t0 = wall();
        detail::fit_rotations(hs.size(), hs.data(), bounds.data(), rs.data(), ok.data());
        const double t1 = wall();
        Eigen::Matrix3d r;
        for (std::size_t k = 0; k < hs.size(); ++k)
            if (fit_rotation(hs[k], &r)) check += r(0, 0) - rs[k](0, 0);
        const double t2 = wall();
        batched = std::min(batched, t1 - t0), single = std::min(single, t2 - t1);
    }
    const double n = static_cast<double>(hs.size());
    std::printf("%s: %zu neighbourhoods (one frame in %zu); per fit, best of 5: batched %.1f ns, one by one %.1f ns\n",
                path, hs.size(), stride, 1e9 * batched / n, 1e9 * single / n);
    // (The one-by-one fits start without the bound, so their last bits
    // may differ; this keeps the loop from being optimized away.)
    if (!(std::abs(check) < 1e-6 * n)) throw std::runtime_error("the batched and single fits disagree");
}

}  // namespace

int main(int argc, char** argv) {
    if (argc < 2 || argc > 3) {
        std::fprintf(stderr, "usage: %s TAKE [STRIDE]\n", argv[0]);
        return 2;
    }
    const std::size_t stride = argc == 3 ? static_cast<std::size_t>(std::max(1, std::atoi(argv[2]))) : 7;
    try {
        report_fit_cost(argv[1], stride);
    } catch (const std::exception& e) {
        std::fprintf(stderr, "%s: %s\n", argv[0], e.what());
        return 1;
    }
    return 0;
}
