"""Metric keys and their display names (shared by the runner and the report)."""

METRIC_NAMES = {"RR_O": "RR(O)", "RR_G": "RR(G)", "OCE": "OCE", "R_O": "R(O)", "R_G": "R(G)"}
