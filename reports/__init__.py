"""HTML reports from result records (plain dicts) and images (numpy arrays).

Imports none of the other penumbra packages. Entry point: `write_report`.
"""
from .diff_page import write_diff_page
from .images import TONE_MAPPING, false_colour, shadow_classes, srgb_png
from .pareto import pareto_front
from .plots import DEFAULT_STUDIES, Panel, Study, error_vs_cost, error_vs_time, plot_study, plot_sweep
from .records import record_key
from .report import write_report
from .scene_images import SceneImages, TechniqueImages

__all__ = ["DEFAULT_STUDIES", "Panel", "SceneImages", "Study", "TechniqueImages", "TONE_MAPPING",
           "error_vs_cost", "error_vs_time", "false_colour", "pareto_front", "plot_study", "plot_sweep", "record_key",
           "shadow_classes", "srgb_png", "write_diff_page", "write_report"]
