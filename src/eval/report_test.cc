#include "facemvs/eval/report.h"

#include <gtest/gtest.h>

namespace facemvs {
namespace {

// The page says what became of every photo: registered, the same photo again (with its
// twin's camera), left out, or not registered with why.
TEST(Report, NamesWhatBecameOfEachPhoto) {
  nlohmann::json r;
  r["capture"] = {{"photos", 6}, {"views_registered", 3}, {"views_held_out", 1}};
  r["pose_sources"] = {
      {"views", {{"a.jpg", "colmap"}, {"b.jpg", "colmap"}, {"c.jpg", "landmarks"}}},
      {"duplicates", {{"a_again.jpg", "a.jpg"}}},
      {"left_out", {{"d.jpg", "blurred (sharpness 3.0 % of the capture's median)"}}},
      {"unregistered", {"e.jpg"}},
      {"why_unregistered", {{"e.jpg", "no face was found in it"}}}};
  const std::string html = ReportHtml(r);
  EXPECT_NE(html.find("3 views registered (2 by COLMAP, 1 from face landmarks, 0 from features; "
                      "1 not registered; 1 more the same photo as a registered one"),
            std::string::npos)
      << html;
  EXPECT_NE(html.find("<td>a_again.jpg</td><td>the same photo as a.jpg: its camera</td>"),
            std::string::npos);
  EXPECT_NE(html.find("<td>d.jpg</td><td>left out: blurred"), std::string::npos);
  EXPECT_NE(html.find("<td>e.jpg</td><td>not registered: no face was found in it</td>"),
            std::string::npos);
}

}  // namespace
}  // namespace facemvs
