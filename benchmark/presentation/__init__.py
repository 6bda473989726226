"""Presenting results: plots and figures, the semantic breakdown, the paper's tables and the HTML report."""
