"""Figure helpers shared by the scripts in paper_figures/: one style, one way to load either data source."""

from legrepurpose.figures.style import load_source, source_label, titled

__all__ = ["load_source", "source_label", "titled"]
