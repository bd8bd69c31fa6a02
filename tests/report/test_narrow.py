"""The page in an 800-px window: every table sits in a wrapper that scrolls sideways (the page never does), with a
shadow as the cue, and the cells may wrap there. Chromium is not on the test machines, so the CSS is checked."""

from __future__ import annotations

import re
from importlib import resources

from flysquirrel.report import render_html


def test_every_table_is_in_a_scrolling_wrapper(run_dir, full_results):
    page = render_html(full_results, run_dir)
    tables = page.count("<table")
    assert tables > 5 and len(re.findall(r'<div class="table-wrap">\s*<table', page)) == tables


def test_the_css_scrolls_tables_with_a_cue_and_wraps_cells_below_900_px():
    css = resources.files("flysquirrel.report").joinpath("templates/report.css").read_text()
    wrap = re.search(r"\.table-wrap\{([^}]*)\}", css).group(1)
    assert "overflow-x:auto" in wrap and "max-width:100%" in wrap
    assert wrap.count("no-repeat local") == 2 and wrap.count("no-repeat scroll") == 2  # the shadows and covers
    narrow = re.search(r"@media \(max-width:900px\)\{(.*)\}\s*$", css, flags=re.S).group(1)
    assert "td{white-space:normal}" in narrow
