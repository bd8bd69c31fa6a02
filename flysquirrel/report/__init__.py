"""The reproduction report (HTML + Markdown) from a run folder's results.json alone."""

from flysquirrel.report.build import SCHEMA, build_report, check_results, load_results, render_html, render_markdown

__all__ = ["SCHEMA", "build_report", "check_results", "load_results", "render_html", "render_markdown"]
