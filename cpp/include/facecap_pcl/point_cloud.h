// SPDX-License-Identifier: MIT
// facecap_pcl: one frame of a Take as a PCL point cloud.
#pragma once

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <vector>

#include "facecap_pcl/take.h"

namespace facecap_pcl {

/// The present points of one frame and, for each point, where it came from.
struct FrameCloud {
    pcl::PointCloud<pcl::PointXYZ>::Ptr cloud;
    std::vector<int> ids;  ///< marker index (or unlabeled column) per point
};

/// The present labeled markers of frame `f` as a PCL cloud.
/// \throws std::out_of_range when `f` is not a frame of the take.
FrameCloud frame_point_cloud(const Take& take, std::size_t f);

/// The present unlabeled points of frame `f` as a PCL cloud.
FrameCloud unlabeled_point_cloud(const Take& take, std::size_t f);

}  // namespace facecap_pcl
