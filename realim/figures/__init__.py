"""Static, publication-ready figures (matplotlib, headless): windows over maps, error curves, dataset overviews.

One module per figure kind (`window`, `errors`, `dataset`) and the house `style` they share with the viewer's
palette (`realim.palette`). Layer: imports base, format and benchmark only.
"""

__all__ = ["dataset", "errors", "style", "window"]
