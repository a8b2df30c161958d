// eval/report.json and a self-contained eval/report.html showing the same numbers.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

namespace facemvs {

// Writes both files atomically. `report` holds "images" and/or "geometry" sections as
// produced by eval; "figures" (optional) lists {"title", "path"} of PNGs beside the page.
void WriteReport(const nlohmann::json& report, const std::string& json_path,
                 const std::string& html_path);
std::string ReportHtml(const nlohmann::json& report);

// Text made safe inside HTML elements and attribute values.
std::string HtmlEscape(const std::string& text);
// `v` with `digits` decimals, as the report pages show figures.
std::string FormatFixed(double v, int digits);

}  // namespace facemvs
