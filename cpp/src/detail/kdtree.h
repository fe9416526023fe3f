// SPDX-License-Identifier: MIT
// facecap_pcl: a FLANN k-d tree (PCL's KdTreeFLANN) for the many small
// searches of the labeling, the streaming cleaner and the face model.
#pragma once

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>

#include <memory>
#include <vector>

namespace facecap_pcl {
namespace detail {

/// pcl::KdTreeFLANN<pcl::PointXYZ> with FLANN's own L2 distance, built in a
/// translation unit without OpenMP. FLANN opens an OpenMP parallel region
/// for every query, even with one core asked for (flann-lib/flann#114):
/// inside our own threads each query then paid a barrier, with a futex
/// system call, for a search of a few dozen points. Here the same FLANN
/// code runs inline; the results are the same.
class KdTree {
public:
    KdTree();
    ~KdTree();
    KdTree(const KdTree&) = delete;
    KdTree& operator=(const KdTree&) = delete;

    /// The points to search (kept by the tree).
    void set_points(pcl::PointCloud<pcl::PointXYZ>::ConstPtr cloud);
    /// KdTreeFLANN::radiusSearch: the points within `radius` of `query`,
    /// nearest first; returns how many.
    int radius_search(const pcl::PointXYZ& query, double radius, std::vector<int>& indices,
                      std::vector<float>& squared_distances) const;
    /// KdTreeFLANN::nearestKSearch: the k nearest points, nearest first.
    int nearest_k_search(const pcl::PointXYZ& query, int k, std::vector<int>& indices,
                         std::vector<float>& squared_distances) const;

private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
};

}  // namespace detail
}  // namespace facecap_pcl
