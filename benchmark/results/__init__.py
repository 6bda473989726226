"""Results: the store (SQLite), runs scored elsewhere, provenance, comparisons and the regression
baseline, the gate's power, history over commits and the judged claims. Reads no method code."""
