// Drawing helpers for the pictures people look at (previews, render strips, overlays): outlined labels, captions
// over panels, readable sizes and a colour bar for colour-mapped values.
#pragma once

#include <opencv2/core.hpp>
#include <string>

namespace mvhr::scene {

// The colour of person id `id` (BGR), the same in every picture and in the 3D viewer: eight distinct colours,
// repeating; ids below 0 take the first.
cv::Scalar id_colour(int id);

// Text in `colour` with a dark outline, readable over any background; `at` is the baseline's left end.
void draw_label(cv::Mat& img, const std::string& text, cv::Point at, double scale, const cv::Scalar& colour);

// The smallest integer factor that brings the long side of a w × h picture to at least `min_long_side` px.
int upscale_factor(int w, int h, int min_long_side);

// `img` (8-bit BGR) enlarged by an integer factor to at least `min_long_side` px on its long side; nearest
// neighbour keeps every source pixel a visible block.
cv::Mat upscaled(const cv::Mat& img, int min_long_side);

// `panel` (8-bit BGR) with a dark band above it holding `caption` in white, the text shrunk to fit the width.
cv::Mat with_caption(const cv::Mat& panel, const std::string& caption);

// `img` (8-bit BGR, colour-mapped with OpenCV's `colormap`, map index 255 at the top of the bar) with a vertical
// colour bar on its right: `top_value` at the top, `bottom_value` at the bottom, five ticks labelled
// "<value> <unit>".
cv::Mat with_colour_bar(const cv::Mat& img, int colormap, double top_value, double bottom_value,
                        const std::string& unit);

}  // namespace mvhr::scene
