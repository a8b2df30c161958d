// A photo's subject mask cut to the visual hull of other photos' masks (Laurentini, "The
// visual hull concept for silhouette-based image understanding", PAMI 1994). A colour model
// alone (GrabCut) joins to the subject background of its colour that touches its outline (a
// pale wall beside a plaster head); from other viewpoints that space lies against other
// background, outside their masks.
#pragma once

#include <Eigen/Geometry>
#include <opencv2/core/mat.hpp>
#include <vector>

#include "facemvs/core/camera.h"
#include "facemvs/core/rigid.h"

namespace facemvs {

struct MaskedView {
  Camera camera;
  Rigid3d cam_from_world;
  cv::Mat mask;  // CV_8U, the camera's size, > 0 on the subject
};

struct VisualHullOptions {
  // The other views' outlines are trusted to within this many pixels.
  int tolerance_px = 2;
  // A point stays in the hull while at most this share of the views that frame it see it
  // outside their mask: GrabCut misses part of the subject in a few photos.
  double max_outside_fraction = 0.1;
  // A point framed by fewer views is not judged (kept).
  int min_views = 4;
  // Steps along each pixel's ray through the box, at most; the step is about a pixel in the
  // other views.
  int max_steps = 2048;
  void Check() const;
};

struct VisualHullSummary {
  int views = 0;
  int64_t pixels_in = 0, pixels_cut = 0;
  double seconds = 0;
};

// The pixels of `view.mask` whose ray meets, inside `box_in_world`, a point the other views'
// masks hold (all but max_outside_fraction of those framing it): CV_8U, 255. Pixels whose ray
// misses the box are cut.
cv::Mat CutToVisualHull(const MaskedView& view, const std::vector<MaskedView>& others,
                        const Eigen::AlignedBox3d& box_in_world, const VisualHullOptions& options,
                        VisualHullSummary* summary = nullptr);

}  // namespace facemvs
