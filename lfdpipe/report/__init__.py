"""Figures (matplotlib, Agg) and the html/markdown report writer."""
