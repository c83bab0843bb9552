#include "scene/picture.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

namespace mvhr::scene {

namespace {

constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;

void require_bgr8(const cv::Mat& img, const char* who) {
  if (img.empty() || img.type() != CV_8UC3)
    throw std::invalid_argument(std::string(who) + ": expected a non-empty 8-bit BGR picture");
}

}  // namespace

cv::Scalar id_colour(int id) {
  static const cv::Scalar kColours[] = {{66, 135, 245}, {245, 96, 66},  {80, 200, 120},  {30, 190, 230},
                                        {180, 90, 220}, {200, 200, 40}, {140, 140, 255}, {90, 160, 90}};
  return kColours[std::size_t(std::max(0, id)) % 8];
}

void draw_label(cv::Mat& img, const std::string& text, cv::Point at, double scale, const cv::Scalar& colour) {
  const int thickness = std::max(1, int(std::lround(scale * 1.5)));
  cv::putText(img, text, at, kFont, scale, cv::Scalar(0, 0, 0), thickness + 2, cv::LINE_AA);
  cv::putText(img, text, at, kFont, scale, colour, thickness, cv::LINE_AA);
}

int upscale_factor(int w, int h, int min_long_side) {
  const int long_side = std::max(w, h);
  if (long_side <= 0) return 1;
  return std::max(1, (min_long_side + long_side - 1) / long_side);
}

cv::Mat upscaled(const cv::Mat& img, int min_long_side) {
  require_bgr8(img, "upscaled");
  const int s = upscale_factor(img.cols, img.rows, min_long_side);
  if (s == 1) return img.clone();
  cv::Mat out;
  cv::resize(img, out, cv::Size(img.cols * s, img.rows * s), 0, 0, cv::INTER_NEAREST);
  return out;
}

cv::Mat with_caption(const cv::Mat& panel, const std::string& caption) {
  require_bgr8(panel, "with_caption");
  const int band = std::clamp(panel.cols / 14, 18, 40);
  // The largest scale (at most the band's) whose text fits the panel's width with a margin.
  double scale = band / 34.0;
  int baseline = 0;
  for (; scale > 0.2; scale *= 0.9)
    if (cv::getTextSize(caption, kFont, scale, 1, &baseline).width <= panel.cols - 8) break;
  cv::Mat out(panel.rows + band, panel.cols, CV_8UC3, cv::Scalar(40, 40, 40));
  panel.copyTo(out(cv::Rect(0, band, panel.cols, panel.rows)));
  const cv::Size text = cv::getTextSize(caption, kFont, scale, 1, &baseline);
  cv::putText(out, caption, cv::Point(4, (band + text.height) / 2), kFont, scale, cv::Scalar(255, 255, 255), 1,
              cv::LINE_AA);
  return out;
}

cv::Mat with_colour_bar(const cv::Mat& img, int colormap, double top_value, double bottom_value,
                        const std::string& unit) {
  require_bgr8(img, "with_colour_bar");
  const int H = img.rows;
  const int bar_w = std::clamp(img.cols / 24, 10, 24);
  const double scale = std::clamp(H / 900.0, 0.35, 0.6);
  int baseline = 0;
  char buf[64];
  int label_w = 0;
  for (double v : {top_value, bottom_value}) {
    std::snprintf(buf, sizeof buf, "%.2f %s", v, unit.c_str());
    label_w = std::max(label_w, cv::getTextSize(buf, kFont, scale, 1, &baseline).width);
  }
  const int margin = 6, text_h = cv::getTextSize("0", kFont, scale, 1, &baseline).height;
  const int pad = text_h;  // room above and below the bar for the end ticks' text
  cv::Mat out(H, img.cols + margin + bar_w + 4 + label_w + margin, CV_8UC3, cv::Scalar(255, 255, 255));
  img.copyTo(out(cv::Rect(0, 0, img.cols, H)));
  const int x0 = img.cols + margin, y0 = pad, bar_h = std::max(2, H - 2 * pad);
  cv::Mat index(bar_h, bar_w, CV_8UC1), bar;
  for (int i = 0; i < bar_h; ++i) index.row(i).setTo(255.0 * (1.0 - double(i) / (bar_h - 1)));
  cv::applyColorMap(index, bar, colormap);
  bar.copyTo(out(cv::Rect(x0, y0, bar_w, bar_h)));
  cv::rectangle(out, cv::Rect(x0 - 1, y0 - 1, bar_w + 2, bar_h + 2), cv::Scalar(0, 0, 0), 1);
  for (int k = 0; k <= 4; ++k) {
    const double t = k / 4.0;
    const int y = y0 + int(std::lround(t * (bar_h - 1)));
    cv::line(out, cv::Point(x0 + bar_w, y), cv::Point(x0 + bar_w + 3, y), cv::Scalar(0, 0, 0), 1);
    std::snprintf(buf, sizeof buf, "%.2f %s", top_value + t * (bottom_value - top_value), unit.c_str());
    cv::putText(out, buf, cv::Point(x0 + bar_w + 5, y + text_h / 2), kFont, scale, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  return out;
}

}  // namespace mvhr::scene
