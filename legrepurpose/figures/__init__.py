"""The paper's figures as package functions, and the blocks they share.

`paper`: `fig5` ... `fig10`; `table2`: Table II; `training`: the training
curve; `style`: one style and the data sources; `panels`: the map drawing
blocks; `conditions`: the loading-condition plots of Figs. 9 and 10. The
scripts in the repository's paper_figures/ are thin command-line wrappers.
"""

from legrepurpose.figures.style import load_source, source_label, titled

__all__ = ["load_source", "source_label", "titled"]
