# fibertune_report: reports written from JSON (markdown, self-contained HTML with inline SVG).
# Torch-free, so its translation units compile in seconds.
add_library(fibertune_report STATIC
  experiment_report.cpp
  svg_chart.cpp
)
target_link_libraries(fibertune_report PUBLIC fibertune_base)
