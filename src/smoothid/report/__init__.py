"""Reports of a consistency check: one self-contained HTML page with SVG figures (Sec. IV).

``render_report(result)`` returns the HTML (verdict, Table 1, datum offsets, warnings, run
details, the flight path, Figs. 2 to 6 and diagnostics); ``figure_svg(result, which)`` draws
one figure as SVG, ``figure_png(result, which)`` the same figure as PNG (matplotlib, imported
only then); ``save_overview_png(result, path)`` writes the after-identification attitude and
radar comparison (Figs. 4 and 5).
"""

from smoothid.report.figures import available_figures, figure_png, figure_svg, save_overview_png
from smoothid.report.html import channel_description, format_estimate, render_report, write_report

__all__ = [
    "render_report",
    "write_report",
    "figure_svg",
    "figure_png",
    "available_figures",
    "save_overview_png",
    "channel_description",
    "format_estimate",
]
