"""`deepnncar report`: the paper's experiments in the simulator as a markdown report with figures.

Entry points: `make_plan`, `build_report` (deepnncar.report.build); data hooks in deepnncar.report.hooks.
"""

from __future__ import annotations

from deepnncar.report.build import SECTIONS, ReportPlan, build_report, make_plan

__all__ = ["SECTIONS", "ReportPlan", "build_report", "make_plan"]
