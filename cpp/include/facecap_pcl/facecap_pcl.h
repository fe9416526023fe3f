// SPDX-License-Identifier: MIT
// facecap_pcl: umbrella header.
#pragma once

#include "facecap_pcl/deformation.h"
#include "facecap_pcl/denoising.h"
#include "facecap_pcl/errors.h"
#include "facecap_pcl/face_model.h"
#include "facecap_pcl/gap_filling.h"
#include "facecap_pcl/io/io.h"
#include "facecap_pcl/labeling.h"
#include "facecap_pcl/local_coords.h"
#include "facecap_pcl/marker_mesh.h"
#include "facecap_pcl/online.h"
#include "facecap_pcl/pipeline.h"
#include "facecap_pcl/point_cloud.h"
#include "facecap_pcl/rigid_fit.h"
#include "facecap_pcl/take.h"
