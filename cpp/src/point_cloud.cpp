// SPDX-License-Identifier: MIT
// facecap_pcl: frames of a Take as PCL clouds.
#include "facecap_pcl/point_cloud.h"

#include <stdexcept>
#include <string>

namespace facecap_pcl {
namespace {

void check_frame(const Take& take, std::size_t f) {
    if (f >= take.num_frames())
        throw std::out_of_range("frame " + std::to_string(f) + " is outside the take (" +
                                std::to_string(take.num_frames()) + " frames)");
}

void push(FrameCloud& out, const Eigen::Vector3d& p, int id) {
    out.cloud->push_back(
            pcl::PointXYZ(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z())));
    out.ids.push_back(id);
}

}  // namespace

FrameCloud frame_point_cloud(const Take& take, std::size_t f) {
    check_frame(take, f);
    FrameCloud out{pcl::PointCloud<pcl::PointXYZ>::Ptr(new pcl::PointCloud<pcl::PointXYZ>), {}};
    for (std::size_t m = 0; m < take.num_markers(); ++m)
        if (take.present(f, m)) push(out, take.at(f, m), static_cast<int>(m));
    return out;
}

FrameCloud unlabeled_point_cloud(const Take& take, std::size_t f) {
    check_frame(take, f);
    FrameCloud out{pcl::PointCloud<pcl::PointXYZ>::Ptr(new pcl::PointCloud<pcl::PointXYZ>), {}};
    for (std::size_t u = 0; u < take.num_unlabeled(); ++u)
        if (take.unlabeled_present(f, u)) push(out, take.unlabeled_at(f, u), static_cast<int>(u));
    return out;
}

}  // namespace facecap_pcl
