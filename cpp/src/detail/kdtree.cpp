// SPDX-License-Identifier: MIT
// facecap_pcl: KdTree, compiled without OpenMP (see kdtree.h and
// cpp/CMakeLists.txt): FLANN's per-query parallel regions compile away.
#include "detail/kdtree.h"

#include <pcl/kdtree/kdtree_flann.h>
#include <flann/flann.hpp>
#include <pcl/kdtree/impl/kdtree_flann.hpp>

namespace facecap_pcl {
namespace detail {
namespace {

// FLANN's L2 distance under a type of our own, so that the k-d tree below is
// instantiated here (without OpenMP), not taken from libpcl_kdtree.
struct L2 : ::flann::L2_Simple<float> {};

}  // namespace

struct KdTree::Impl {
    pcl::KdTreeFLANN<pcl::PointXYZ, L2> tree;
};

KdTree::KdTree() : impl_(std::make_unique<Impl>()) {}
KdTree::~KdTree() = default;

void KdTree::set_points(pcl::PointCloud<pcl::PointXYZ>::ConstPtr cloud) { impl_->tree.setInputCloud(cloud); }

int KdTree::radius_search(const pcl::PointXYZ& query, double radius, std::vector<int>& indices,
                          std::vector<float>& squared_distances) const {
    return impl_->tree.radiusSearch(query, radius, indices, squared_distances);
}

int KdTree::nearest_k_search(const pcl::PointXYZ& query, int k, std::vector<int>& indices,
                             std::vector<float>& squared_distances) const {
    return impl_->tree.nearestKSearch(query, k, indices, squared_distances);
}

}  // namespace detail
}  // namespace facecap_pcl
